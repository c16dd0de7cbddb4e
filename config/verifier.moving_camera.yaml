# verifier for a MOVING CAMERA (on an arm or a pan-tilt unit): one image topic; the node calls
# pose_service (nav_msgs/srv/GetPlan) with each needed view's pose and uses the first image stamped
# after the answer plus settle_s. The bundle must give a pose for every view.
#   ros2 run viewsel_ros verifier --ros-args --params-file config/verifier.moving_camera.yaml -p model_dir:=/path/to/model
/**:
  ros__parameters:
    camera_topic: camera/image_raw
    image_type: raw           # or compressed; a camera_topic named <base>/compressed is CompressedImage anyway
    pose_service: request_pose
    pose_timeout_s: 10.0      # the longest motion between two views, with margin
    settle_s: 0.2             # let the arm stop shaking before an image counts
    image_timeout_s: 2.0
    stamp_source: header      # receipt for a camera that stamps 0 or with its own clock (settle_s covers latency)
    max_image_age_s: 1.0      # older images do not count (0 = no limit)
    min_confidence: 0.0
    max_views: 0
    camera_reliability: best_effort
    camera_depth: 5
