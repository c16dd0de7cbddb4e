# viewsel_ros views file: which topic carries which viewpoint, and where that viewpoint is.
# `viewsel train BAG... --views this_file.yaml --out model/`
#
# Recording contract (one rosbag2 bag, MCAP or sqlite3, or several):
#   - one topic per view: sensor_msgs/msg/Image (rgb8, bgr8, rgba8, bgra8, mono8, mono16)
#     or sensor_msgs/msg/CompressedImage (jpeg, png); legacy names like sensor_msgs/Image are fine;
#   - trigger_topic (std_msgs/msg/Header, frame_id = trial id, may be empty): each message starts a trial;
#     the LAST image of each view received after it and before the next trigger belongs to that trial;
#   - outcome_topic (std_msgs/msg/String: the class name, e.g. success / failure; any number of
#     classes) for the current trial, or a sidecar CSV `trial,label` passed with --labels.
#
# Live image types (the verifier on a fixed rig subscribes each view with its own type; bags are read
# by the type they hold): `compressed: true` = the camera publishes sensor_msgs/msg/CompressedImage,
# `compressed: false` = sensor_msgs/msg/Image; not given = CompressedImage for a topic named the
# image_transport way (<base>/compressed), else the verifier's `image_type` parameter (default raw).
# This file is such a mixed rig: view_00 raw, view_01 compressed (by the field), overview compressed
# (by its topic's name); a test trains on a bag of it and runs the verifier on it as a fixed rig.

frame_id: world                     # frame of the poses below (and of the verifier's pose requests)
trigger_topic: /viewsel/task_done   # default
outcome_topic: /viewsel/outcome     # default
success_class: success              # default; every other class is a kind of failure

views:
  - name: view_00                   # letters, digits, _; unique
    topic: /viewsel/view_00/image   # unique
    pose:                           # optional: the camera pose in frame_id (metres, unit quaternion x y z w)
      position: [0.30, 0.00, 0.15]
      orientation: [0.0, 0.2588190, 0.0, -0.9659258]
    generic: false                  # optional: true marks a far whole-scene baseline view
  - name: view_01
    topic: /viewsel/view_01/image
    pose:
      position: [0.00, 0.30, 0.15]
      orientation: [0.1830127, 0.1830127, -0.6830127, -0.6830127]
    roi: [80, 40, 160, 160]         # optional: crop [x, y, w, h] in pixels applied before the CNN
    compressed: true                # optional: the live camera publishes CompressedImage (jpeg/png)
  - name: overview
    topic: /camera/overview/image_raw/compressed   # image_transport naming: CompressedImage
    generic: true
