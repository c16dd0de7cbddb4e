# viewsel_ros replay rig: plays recorded trials from contract bags as if live (fixed cameras, or one
# moving camera that serves the pose service). Every parameter with its default (see
# viewsel_ros/nodes/replay_rig.py).
#
#   ros2 run viewsel_ros replay_rig --ros-args --params-file config/replay_rig.yaml -p bags:=[held_out.mcap]
#   viewsel node replay_rig --ros-args --params-file config/replay_rig.yaml -p bags:=[held_out.mcap]
#
# Services: next_trial (std_srvs/srv/Trigger: start the next trial now; message
# "trial=<id> truth=<class> index=<n>"), pose_service (nav_msgs/srv/GetPlan, moving camera).
# Publishes: the images (fresh stamps, rate_hz), trigger_topic (Header, frame_id = trial id),
# outcome_topic (String, the recorded outcome, right after the trigger).
/**:
  ros__parameters:
    # bags: [held_out_01.mcap, held_out_02]   # REQUIRED: contract bags, played in order
    views_file: ""                 # views file; "" = every image topic of the bags is a view (no poses)
    labels: ""                     # labels CSV 'trial,label' overriding the recorded outcomes
    camera_topic: ""               # moving camera topic (needs poses); "" = fixed rig: each view on its topic
    image_type: raw                # raw | compressed
    encoding: ""                   # raw: rgb8 bgr8 rgba8 bgra8 mono8 mono16; compressed: jpeg png; "" = rgb8 / jpeg
    rate_hz: 10.0                  # image publishing rate
    pose_service: request_pose     # GetPlan server (moving camera)
    pose_tolerance_m: 0.05         # goal within this distance of a stored view pose = reachable
    pose_tolerance_rad: 0.1        # ... and within this rotation angle
    move_delay_s: 0.0              # simulated motion time before the answer (old view shown meanwhile)
    trigger_topic: ""              # "" = the views file's (/viewsel/task_done); task_done to drive a collector
    outcome_topic: ""              # "" = the views file's (/viewsel/outcome); outcome to drive a collector
    autoplay: false                # start the next trial every period_s
    period_s: 2.0
    loop: false                    # after the last trial start again from the first
    camera_reliability: reliable   # image publisher QoS: reliable (matches every subscriber) | best_effort
    camera_depth: 5
