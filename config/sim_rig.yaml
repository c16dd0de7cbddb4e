# viewsel_ros sim rig: a live simulated task rig (MuJoCo, offscreen): each trial is a fresh physics run,
# one moving camera goes to ANY pose the pose service is asked for, the true outcome is published for
# scoring. Every parameter with its default (see viewsel_ros/nodes/sim_rig.py).
#
#   ros2 run viewsel_ros sim_rig --ros-args --params-file config/sim_rig.yaml
#   viewsel node sim_rig --ros-args --params-file config/sim_rig.yaml -p scene:=two_sided
#   viewsel node verifier --ros-args -p model_dir:=model/ -p camera_topic:=camera/image
#   ros2 service call /run_trial std_srvs/srv/Trigger      # message "trial=<id> truth=<class> index=<n>"
#
# Services: run_trial and next_trial (std_srvs/srv/Trigger: run a fresh trial now), pose_service
# (nav_msgs/srv/GetPlan: goal = camera pose in frame "world"; empty plan = unreachable).
# Publishes: camera_topic (the current frame at rate_hz, fresh stamps), trigger_topic (Header,
# frame_id = trial id, after the trial's first frame is in place), outcome_topic (String, the true
# outcome), truth_topic (DiagnosticStatus, the true state), standard_views (PoseArray, latched).
/**:
  ros__parameters:
    scene: insertion               # insertion | two_sided
    seed: 1                        # trial sequence; the generator's default is 0, so these are unseen trials
    balance: true                  # aim each trial at the class that is behind so far (labels still from the physics)
    fine_classes: false            # insertion only: outcomes rim / tilted / failure / success
    width: 320
    height: 240
    noise: true                    # the trial's pixel noise on every rendered frame
    camera_topic: camera/image     # the moving camera (relative: the verifier's camera_topic:=camera/image)
    image_type: raw                # raw | compressed
    encoding: ""                   # raw: rgb8 bgr8 rgba8 bgra8 mono8 mono16; compressed: jpeg png; "" = rgb8 / jpeg
    camera_reliability: reliable   # image publisher QoS: reliable (matches every subscriber) | best_effort
    camera_depth: 5
    rate_hz: 10.0                  # runtime: publishing rate (a frame is rendered only after a move or a trial)
    pose_service: request_pose     # GetPlan server that moves the camera
    move_delay_s: 0.0              # runtime: simulated motion time before the answer (old frame shown meanwhile)
    workspace_radius_m: 0.0        # runtime: reachable distance from the origin; 0 = 1.25 x the farthest standard view
    min_clearance_m: 0.01          # runtime: closest a camera may be to a surface (the near clipping plane is 1 cm)
    trigger_topic: task_done       # relative: what the verifier listens to
    outcome_topic: outcome
    truth_topic: truth
    trial_prefix: sim              # trial ids sim_0000, sim_0001, ...
    start_topic: ""                # Header topic that starts a trial (frame_id = trial id); "" = off; not trigger_topic
    autoplay: false                # runtime: run a trial every period_s
    period_s: 2.0                  # runtime
