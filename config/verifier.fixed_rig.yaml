# verifier for a FIXED RIG: one camera per view, publishing on the topics named in the bundle's
# views file (remap them if your drivers use other names, e.g. -r /viewsel/view_00/image:=/cam0/image_raw).
# On task_done (or a verify call) the first image of each needed view stamped after the trigger is used.
#   ros2 run viewsel_ros verifier --ros-args --params-file config/verifier.fixed_rig.yaml -p model_dir:=/path/to/model
/**:
  ros__parameters:
    camera_topic: ""          # fixed rig
    image_type: raw           # views that do not say; `compressed: true` in the views file or a
                              # <base>/compressed topic makes that view's camera CompressedImage
    image_timeout_s: 1.0      # cameras at >= 10 Hz: one second without a fresh image is a fault
    stamp_source: header      # receipt for cameras that stamp 0 or with a clock of their own
    max_image_age_s: 1.0      # older images do not count (0 = no limit)
    min_confidence: 0.0
    max_views: 0              # the bundle's budget
    camera_reliability: best_effort
    camera_depth: 5
