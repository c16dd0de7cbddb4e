# viewsel_ros collector: on each task_done, capture one image per view and republish it on the
# views file's topics, so `ros2 bag record -s mcap <view topics> /viewsel/task_done /viewsel/outcome`
# records a training bag. Every parameter with its default (see viewsel_ros/nodes/collector.py).
#
#   ros2 run viewsel_ros collector --ros-args --params-file config/collector.yaml -p views_file:=views.yaml
#   viewsel node collector --ros-args --params-file config/collector.yaml -p views_file:=views.yaml
#
# Inputs (relative names, remap them): task_done (std_msgs/msg/Header, frame_id = trial id),
# outcome (std_msgs/msg/String, relayed after the trial's images), the camera topic(s).
# Outputs: the views file's trigger_topic, one topic per view, outcome_topic; `collected`
# (diagnostic_msgs/msg/DiagnosticStatus per trial: which views were captured or skipped and why).
/**:
  ros__parameters:
    views_file: ""                 # REQUIRED: views file (YAML) = views, poses and the OUTPUT topics
    camera_topic: ""               # moving camera image topic; "" = fixed rig (then set camera_topics)
    # camera_topics: [/cam_left/image_raw, /cam_right/image_raw]  # fixed rig: INPUT topic per view, views-file order
    image_type: raw                # raw (sensor_msgs/msg/Image) | compressed (CompressedImage); republished as is
    pose_service: request_pose     # nav_msgs/srv/GetPlan that moves the camera (moving camera)
    pose_timeout_s: 10.0           # per view: longest wait for the pose service to appear and answer
    image_timeout_s: 2.0           # per view (moving) / per trial (fixed): longest wait for a fresh image
    settle_s: 0.0                  # moving: image must be stamped this long after the pose answer
    trigger_gap_s: 0.05            # pause after republishing the trigger, so recorders log it first
    camera_reliability: ""         # "" (sensor-data QoS: best effort) | best_effort | reliable
    camera_depth: 0                # camera subscription depth; 0 = sensor-data default (5)
