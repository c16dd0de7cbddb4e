# viewsel_ros verifier node: every parameter with its default.
#   ros2 run viewsel_ros verifier --ros-args --params-file config/verifier.yaml -p model_dir:=/path/to/model
#   (or, in the project's .venv with nothing sourced: viewsel node verifier --ros-args ...)
# Topics and services are relative names: a namespace (-r __ns:=/robot) or a remap
# (-r task_done:=/executive/done) moves them. Bad values are refused with the reason, at start
# (the node exits with one line and code 1) and when set at runtime (ros2 param set ...).
# "read only" parameters are fixed at start (restart the node to change them).
/**:
  ros__parameters:
    # Model bundle directory, from `viewsel train BAG... --views views.yaml --out DIR`. Required to
    # configure. The verifier is a managed (lifecycle) node: model_dir may be changed while it is
    # unconfigured (refused with the reason while inactive or active), so one process can switch
    # bundles per task: deactivate, cleanup, `ros2 param set /viewsel_verifier model_dir DIR`, configure, activate.
    model_dir: ""

    # true = configure and activate at start (`ros2 run ... verifier` verifies at once; a bad bundle
    # makes the process exit 1 with one line). false = start unconfigured and wait for a lifecycle
    # manager or `ros2 lifecycle set /viewsel_verifier configure` (a bad bundle then fails that
    # transition with the reason logged and on /diagnostics; the node keeps running). Read only.
    autostart: true

    # onnxruntime execution providers of the backbone, a comma list in order of preference: cpu,
    # cuda, tensorrt (e.g. "cuda,cpu"; the CPU is always appended as the last fallback). Checked at
    # configure against onnxruntime.get_available_providers(): one that is not installed fails
    # configure with one line naming what is available (cuda needs onnxruntime-gpu). Read only.
    providers: cpu

    # A `verify` call this many seconds or less after a `task_done` does not start a second
    # verification: it waits for that trial's verdict and answers with it (the answer ends with
    # ` trial=<id>`: the task_done's trial). One verify call per task_done; a verify without a recent
    # task_done verifies on its own (trial verify_<n>). 0 = never pair (>= 0).
    pair_window_s: 2.0

    # active: capture the IOV (information view) first, let the model rank the views from it, classify
    #         the best one (the OCV), fall back to the next-ranked ones within the budget;
    # static: take the views in order of their cross-validated accuracy.
    # Default: active when the bundle has an IOV, else static ("active" is refused without an IOV).
    # mode, max_views and max_miss_rate are the bundle's: they exist while configured (declared at
    # configure with the bundle's defaults and checks, undeclared at cleanup); a value given here or
    # with -p applies at every configure, one set at run time lasts until cleanup.
    # mode: static

    # Moving camera: its single image topic (the node asks pose_service to move it per view).
    # Empty = fixed rig: one camera per view, on the topics the bundle names. Read only.
    camera_topic: ""

    # raw = sensor_msgs/msg/Image (rgb8, bgr8, rgba8, bgra8, mono8, mono16),
    # compressed = sensor_msgs/msg/CompressedImage (jpeg, png). Read only.
    # The default for the views that do not say: a view with `compressed: true|false` in the views file
    # is subscribed with that type, and a topic named the image_transport way (<base>/compressed) as
    # CompressedImage, so a fixed rig may mix raw and compressed cameras (config/views.example.yaml does).
    image_type: raw

    # nav_msgs/srv/GetPlan service that moves the camera (moving camera only): goal = the view's pose in
    # the bundle's frame, empty start, tolerance 0; answer when there; empty plan = unreachable. Read only.
    pose_service: request_pose

    # Seconds to wait for the pose service's answer before the view counts as failed (> 0).
    pose_timeout_s: 10.0

    # Seconds to wait for a fresh image: stamped after the pose answer + settle_s (moving camera) or
    # after the trigger's stamp (fixed rig), see stamp_source and max_image_age_s (> 0).
    image_timeout_s: 2.0

    # Seconds after the pose answer before an image counts (camera shake, auto exposure) (>= 0).
    settle_s: 0.0

    # The time of an image: header = its header stamp (the camera's clock; the capture time), or
    # receipt = this node's clock when the message arrived, for a camera that stamps 0 ("stamp 0: the
    # camera does not stamp its images; set stamp_source:=receipt") or keeps a clock of its own
    # (transport latency then counts as age; on a moving camera let settle_s cover it).
    # With header, a stamp more than 0.1 s after the image's arrival is refused (the camera's clock is
    # ahead of this node's) and the next view is tried.
    stamp_source: header

    # An image older than this (seconds, by stamp_source, when it would be used) does not count; when
    # no younger one comes within image_timeout_s the view fails and the next is tried (>= 0; 0 = no
    # limit). 1 s: a healthy camera's images arrive tens of ms old; older ones mean a trigger stamped
    # long ago, a clock offset or a lagging link. Raise it for cameras slower than 1 Hz.
    max_image_age_s: 1.0

    # ROS's own: true = the node's clock follows /clock. Until the first /clock message the clock
    # reads 0, which is never taken for "now": a verification waits for /clock (at most
    # image_timeout_s, then STALE "waiting for /clock (use_sim_time is true): ..."), and /diagnostics
    # says "waiting for /clock (use_sim_time is true)" (WARN).
    # use_sim_time: false

    # Below this final (fused) confidence the verdict abstains: level WARN, "abstain: ..." ([0, 1]).
    min_confidence: 0.0

    # Fallback budget: at most this many views are classified per verification (0 = the bundle's).
    max_views: 0

    # Largest acceptable fraction of failed trials called success (0 = off). Default: the bundle's
    # (`viewsel train --max-miss-rate A`; certified by Learn then Test with probability 1 - delta over the
    # training trials). A success then needs the certified confidence threshold; below it the next-ranked
    # view is taken, and once the budget is spent the verdict is uncertain (see on_uncertain). Only a rate
    # the bundle certified for the mode and budget is accepted (a larger one uses the threshold of the
    # largest certified rate below it); an uncertified one is refused with the reason ([0, 1)).
    # max_miss_rate: 0.05

    # An uncertain verdict (a success below the certified threshold, budget spent):
    # abstain = WARN "abstain: ... (uncertain: ...)"; failure = ERROR with the most probable other class
    # (for tasks where a retry is cheap; min_confidence does not apply to it).
    on_uncertain: abstain

    # Camera subscription QoS. Defaults = sensor-data QoS (best effort, depth 5); a best-effort
    # subscription also receives from reliable publishers. Read only.
    camera_reliability: best_effort   # best_effort | reliable
    camera_depth: 5                   # also the number of images kept per camera topic

    # Forest bundles: publish the heat map of the OCV image (sensor_msgs/msg/Image, rgb8) on `heatmap`
    # after each verdict. Ignored for an SVM bundle (no heat maps, no such topic). Can be changed at runtime.
    publish_heatmap: true

    # Do not trust an image unlike its view's training images (its novelty score above the bundle's
    # threshold, `viewsel train --novelty-quantile`): the next-ranked view is taken; when every image
    # is unfamiliar the verdict abstains (WARN) with the reason. A view whose last 3 images were all
    # unfamiliar makes /diagnostics WARN ("camera <view> moved or blocked?"). Ignored for a bundle
    # without novelty scorers. Can be changed at runtime.
    check_novelty: true
