# viewsel_ros verifier node: every parameter with its default.
#   ros2 run viewsel_ros verifier --ros-args --params-file config/verifier.yaml -p model_dir:=/path/to/model
#   (or, in the project's .venv with nothing sourced: viewsel node verifier --ros-args ...)
# Topics and services are relative names: a namespace (-r __ns:=/robot) or a remap
# (-r task_done:=/executive/done) moves them. Bad values are refused with the reason, at start
# (the node exits with one line and code 1) and when set at runtime (ros2 param set ...).
# "read only" parameters are fixed at start (restart the node to change them).
/**:
  ros__parameters:
    # Model bundle directory, from `viewsel train BAG... --views views.yaml --out DIR`. Required, read only.
    model_dir: ""

    # active: capture the IOV (information view) first, let the model rank the views from it, classify
    #         the best one (the OCV), fall back to the next-ranked ones within the budget;
    # static: take the views in order of their cross-validated accuracy.
    # Default: active when the bundle has an IOV, else static ("active" is refused without an IOV).
    # mode: static

    # Moving camera: its single image topic (the node asks pose_service to move it per view).
    # Empty = fixed rig: one camera per view, on the topics the bundle names. Read only.
    camera_topic: ""

    # raw = sensor_msgs/msg/Image (rgb8, bgr8, rgba8, bgra8, mono8, mono16),
    # compressed = sensor_msgs/msg/CompressedImage (jpeg, png). Read only.
    image_type: raw

    # nav_msgs/srv/GetPlan service that moves the camera (moving camera only): goal = the view's pose in
    # the bundle's frame, empty start, tolerance 0; answer when there; empty plan = unreachable. Read only.
    pose_service: request_pose

    # Seconds to wait for the pose service's answer before the view counts as failed (> 0).
    pose_timeout_s: 10.0

    # Seconds to wait for a fresh image: stamped after the pose answer + settle_s (moving camera) or
    # after the trigger's stamp (fixed rig) (> 0).
    image_timeout_s: 2.0

    # Seconds after the pose answer before an image counts (camera shake, auto exposure) (>= 0).
    settle_s: 0.0

    # Below this final (fused) confidence the verdict abstains: level WARN, "abstain: ..." ([0, 1]).
    min_confidence: 0.0

    # Fallback budget: at most this many views are classified per verification (0 = the bundle's).
    max_views: 0

    # Camera subscription QoS. Defaults = sensor-data QoS (best effort, depth 5); a best-effort
    # subscription also receives from reliable publishers. Read only.
    camera_reliability: best_effort   # best_effort | reliable
    camera_depth: 5                   # also the number of images kept per camera topic

    # Forest bundles: publish the heat map of the OCV image (sensor_msgs/msg/Image, rgb8) on `heatmap`
    # after each verdict. Ignored for an SVM bundle (no heat maps, no such topic). Can be changed at runtime.
    publish_heatmap: true
