scene: insertion
seed: 0
trials: 40
generator:
  module: viewsel_ros.sim.generate
  mujoco: 4.0.1
  balance: true
  scene_options: {}
  command: viewsel simulate --scene insertion --trials 40 --out bags/insertion_40 --seed 0
  call: generate('insertion', 40, 'bags/insertion_40', seed=0, width=320, height=240, image_format='jpeg', jpeg_quality=75,
    balance=True)
image:
  width: 320
  height: 240
  format: jpeg
  jpeg_quality: 75
  fovy_deg: 50.0
  camera_jitter: {position_std_mm: 3.0, angle_std_deg: 0.6}
  noise_std_range: [2.0, 5.0]
bag: insertion_40
views_file: insertion_40.views.yaml
classes: [failure, success]
class_counts: {failure: 20, success: 20}
views:
- name: view_00
  ring: close
  poi: [0.0, 0.0, 0.015]
  distance: 0.2
  azimuth_deg: 15.0
  elevation_deg: 8.0
  generic: false
- name: view_01
  ring: close
  poi: [0.0, 0.0, 0.015]
  distance: 0.2
  azimuth_deg: 87.0
  elevation_deg: 8.0
  generic: false
- name: view_02
  ring: close
  poi: [0.0, 0.0, 0.015]
  distance: 0.2
  azimuth_deg: 159.0
  elevation_deg: 8.0
  generic: false
- name: view_03
  ring: close
  poi: [0.0, 0.0, 0.015]
  distance: 0.2
  azimuth_deg: 231.0
  elevation_deg: 8.0
  generic: false
- name: view_04
  ring: close
  poi: [0.0, 0.0, 0.015]
  distance: 0.2
  azimuth_deg: 303.0
  elevation_deg: 8.0
  generic: false
- name: view_05
  ring: low
  poi: [0.0, 0.0, 0.01]
  distance: 0.32
  azimuth_deg: 51.0
  elevation_deg: 35.0
  generic: false
- name: view_06
  ring: low
  poi: [0.0, 0.0, 0.01]
  distance: 0.32
  azimuth_deg: 123.0
  elevation_deg: 35.0
  generic: false
- name: view_07
  ring: low
  poi: [0.0, 0.0, 0.01]
  distance: 0.32
  azimuth_deg: 195.0
  elevation_deg: 35.0
  generic: false
- name: view_08
  ring: low
  poi: [0.0, 0.0, 0.01]
  distance: 0.32
  azimuth_deg: 267.0
  elevation_deg: 35.0
  generic: false
- name: view_09
  ring: low
  poi: [0.0, 0.0, 0.01]
  distance: 0.32
  azimuth_deg: 339.0
  elevation_deg: 35.0
  generic: false
- name: view_10
  ring: mid
  poi: [0.0, 0.0, 0.15]
  distance: 0.6
  azimuth_deg: 0.0
  elevation_deg: 15.0
  generic: false
- name: view_11
  ring: mid
  poi: [0.0, 0.0, 0.15]
  distance: 0.6
  azimuth_deg: 72.0
  elevation_deg: 15.0
  generic: false
- name: view_12
  ring: mid
  poi: [0.0, 0.0, 0.15]
  distance: 0.6
  azimuth_deg: 144.0
  elevation_deg: 15.0
  generic: false
- name: view_13
  ring: mid
  poi: [0.0, 0.0, 0.15]
  distance: 0.6
  azimuth_deg: 216.0
  elevation_deg: 15.0
  generic: false
- name: view_14
  ring: mid
  poi: [0.0, 0.0, 0.15]
  distance: 0.6
  azimuth_deg: 288.0
  elevation_deg: 15.0
  generic: false
- name: view_15
  ring: high
  poi: [0.0, 0.0, 0.3]
  distance: 0.5
  azimuth_deg: 36.0
  elevation_deg: 55.0
  generic: false
- name: view_16
  ring: high
  poi: [0.0, 0.0, 0.3]
  distance: 0.5
  azimuth_deg: 108.0
  elevation_deg: 55.0
  generic: false
- name: view_17
  ring: high
  poi: [0.0, 0.0, 0.3]
  distance: 0.5
  azimuth_deg: 180.0
  elevation_deg: 55.0
  generic: false
- name: view_18
  ring: high
  poi: [0.0, 0.0, 0.3]
  distance: 0.5
  azimuth_deg: 252.0
  elevation_deg: 55.0
  generic: false
- name: view_19
  ring: high
  poi: [0.0, 0.0, 0.3]
  distance: 0.5
  azimuth_deg: 324.0
  elevation_deg: 55.0
  generic: false
- name: view_20
  ring: generic
  poi: [0.15, 0.15, 0.12]
  distance: 1.5
  azimuth_deg: 240.0
  elevation_deg: 28.0
  generic: true
trial_states:
- trial: trial_0000
  label: success
  fine_label: success
  intent: success
  offset_mm: [1.88, -1.42]
  tilt0_deg: 3.056
  tilt_dir_deg: 322.52
  yaw_deg: -8.73
  depth_mm: 30.029
  tilt_deg: 1.104
  tip_mm: [1.363, -1.193, -30.029]
  leg_gap_mm: -0.5
  settled: true
  occluded: [view_05]
  occlusion: {view_05: 0.556}
  clutter:
  - kind: soup_can
    position: [-0.0076, -0.1754, -0.0001]
    colour: [0.151, 0.614, 0.994]
    material: clutter_dots
  - kind: mug
    position: [0.1042, 0.1255, 0.0449]
    colour: [0.65, 0.467, 0.79]
    material: clutter_stripes
  lighting: {key_diffuse: 0.7322, fill_diffuse: 0.2383, ambient: 0.1359, key_azimuth_deg: 85.6248}
  materials: {plate: plate_walnut, floor: floor_boards, leg: leg_birch}
  noise_std: 2.475
- trial: trial_0001
  label: failure
  fine_label: rim
  intent: failure
  offset_mm: [-5.181, -2.772]
  tilt0_deg: 1.136
  tilt_dir_deg: 61.23
  yaw_deg: -8.03
  depth_mm: 0.293
  tilt_deg: 1.505
  tip_mm: [-5.484, -3.324, -0.293]
  leg_gap_mm: 29.011
  settled: true
  occluded: [view_02]
  occlusion: {view_02: 1.0}
  clutter:
  - kind: soup_can
    position: [-0.1665, 0.0783, -0.0001]
    colour: [0.164, 0.679, 0.685]
    material: clutter_stripes
  lighting: {key_diffuse: 0.5355, fill_diffuse: 0.2156, ambient: 0.2494, key_azimuth_deg: 276.1588}
  materials: {plate: plate_oak, floor: floor_boards, leg: leg_birch}
  noise_std: 3.294
- trial: trial_0002
  label: success
  fine_label: success
  intent: success
  offset_mm: [1.735, 0.016]
  tilt0_deg: 0.516
  tilt_dir_deg: 31.67
  yaw_deg: 4.47
  depth_mm: 30.151
  tilt_deg: 0.063
  tip_mm: [1.726, -0.008, -30.151]
  leg_gap_mm: -0.182
  settled: true
  occluded: [view_03, view_07, view_13]
  occlusion: {view_03: 1.0, view_07: 0.778, view_10: 0.111, view_13: 1.0, view_20: 0.111}
  clutter:
  - kind: mug
    position: [0.2251, -0.0234, 0.0449]
    colour: [0.274, 0.244, 0.307]
    material: clutter_dots
  - kind: sugar_box
    position: [-0.0978, -0.0666, 0.0878]
    colour: [0.587, 0.441, 0.217]
    material: clutter_stripes
  - kind: pear
    position: [0.0755, -0.2334, -0.0184]
    colour: [0.885, 0.459, 0.283]
    material: clutter_dots
  lighting: {key_diffuse: 0.7499, fill_diffuse: 0.1794, ambient: 0.2844, key_azimuth_deg: 319.8466}
  materials: {plate: plate_walnut, floor: floor_gravel, leg: leg_white}
  noise_std: 3.191
- trial: trial_0003
  label: failure
  fine_label: failure
  intent: failure
  offset_mm: [-12.388, 5.131]
  tilt0_deg: 2.574
  tilt_dir_deg: 37.3
  yaw_deg: 9.93
  depth_mm: 0.391
  tilt_deg: 2.765
  tip_mm: [-13.517, 4.272, -0.391]
  leg_gap_mm: 28.274
  settled: true
  occluded: [view_08]
  occlusion: {view_08: 1.0, view_14: 0.444}
  clutter:
  - kind: sugar_box
    position: [-0.0012, -0.1601, 0.0379]
    colour: [0.641, 0.54, 0.864]
    material: clutter_brick
  lighting: {key_diffuse: 0.5559, fill_diffuse: 0.1849, ambient: 0.1846, key_azimuth_deg: 238.4844}
  materials: {plate: plate_walnut, floor: floor_carpet, leg: leg_white}
  noise_std: 2.457
- trial: trial_0004
  label: success
  fine_label: success
  intent: success
  offset_mm: [-0.773, -1.37]
  tilt0_deg: 4.487
  tilt_dir_deg: 298.44
  yaw_deg: -9.2
  depth_mm: 29.692
  tilt_deg: 1.723
  tip_mm: [-1.241, -0.57, -29.692]
  leg_gap_mm: -0.555
  settled: true
  occluded: []
  occlusion: {}
  clutter:
  - kind: pear
    position: [-0.0883, 0.1335, 0.0316]
    colour: [0.289, 0.619, 0.401]
    material: clutter_brick
  lighting: {key_diffuse: 0.6477, fill_diffuse: 0.167, ambient: 0.2573, key_azimuth_deg: 307.1561}
  materials: {plate: plate_white, floor: floor_gravel, leg: leg_black}
  noise_std: 2.745
- trial: trial_0005
  label: failure
  fine_label: rim
  intent: failure
  offset_mm: [-8.316, 1.494]
  tilt0_deg: 4.32
  tilt_dir_deg: 52.05
  yaw_deg: -5.73
  depth_mm: 0.363
  tilt_deg: 4.683
  tip_mm: [-9.781, -0.382, -0.363]
  leg_gap_mm: 27.284
  settled: true
  occluded: [view_07, view_13]
  occlusion: {view_00: 0.333, view_05: 0.111, view_07: 1.0, view_13: 1.0}
  clutter:
  - kind: cracker_box
    position: [-0.1704, -0.043, 0.0549]
    colour: [0.813, 0.481, 0.936]
    material: clutter_speckle
  - kind: soup_can
    position: [0.1101, 0.0693, 0.0499]
    colour: [0.875, 0.128, 0.409]
    material: clutter_brick
  lighting: {key_diffuse: 0.5729, fill_diffuse: 0.1115, ambient: 0.1051, key_azimuth_deg: 282.9677}
  materials: {plate: plate_oak, floor: floor_tiles, leg: leg_birch}
  noise_std: 4.34
- trial: trial_0006
  label: success
  fine_label: success
  intent: success
  offset_mm: [0.911, 1.565]
  tilt0_deg: 1.012
  tilt_dir_deg: 10.53
  yaw_deg: -4.12
  depth_mm: 30.147
  tilt_deg: 0.245
  tip_mm: [0.802, 1.53, -30.147]
  leg_gap_mm: -0.258
  settled: true
  occluded: [view_02, view_12]
  occlusion: {view_02: 1.0, view_06: 0.444, view_07: 0.222, view_12: 1.0, view_17: 0.111}
  clutter:
  - kind: mug
    position: [-0.0745, 0.0378, 0.0449]
    colour: [0.93, 0.261, 0.32]
    material: clutter_dots
  lighting: {key_diffuse: 0.7342, fill_diffuse: 0.113, ambient: 0.2868, key_azimuth_deg: 128.416}
  materials: {plate: plate_birch, floor: floor_tiles, leg: leg_black}
  noise_std: 4.823
- trial: trial_0007
  label: failure
  fine_label: failure
  intent: failure
  offset_mm: [3.008, -10.008]
  tilt0_deg: 1.144
  tilt_dir_deg: 84.72
  yaw_deg: 5.29
  depth_mm: 0.246
  tilt_deg: 1.195
  tip_mm: [2.953, -10.636, -0.246]
  leg_gap_mm: 29.325
  settled: true
  occluded: [view_02]
  occlusion: {view_01: 0.222, view_02: 1.0}
  clutter:
  - kind: sugar_box
    position: [-0.0642, 0.0999, 0.0199]
    colour: [0.678, 0.533, 0.48]
    material: clutter_stripes
  - kind: pear
    position: [0.1139, 0.1355, 0.0316]
    colour: [0.256, 0.564, 0.591]
    material: clutter_brick
  lighting: {key_diffuse: 0.6358, fill_diffuse: 0.2861, ambient: 0.2808, key_azimuth_deg: 73.4716}
  materials: {plate: plate_birch, floor: floor_carpet, leg: leg_white}
  noise_std: 3.67
- trial: trial_0008
  label: failure
  fine_label: tilted
  intent: failure
  offset_mm: [-0.009, -0.86]
  tilt0_deg: 5.399
  tilt_dir_deg: 207.58
  yaw_deg: 9.78
  depth_mm: 29.418
  tilt_deg: 3.082
  tip_mm: [0.947, -0.335, -29.418]
  leg_gap_mm: -0.676
  settled: false
  occluded: [view_00, view_07, view_08, view_14]
  occlusion: {view_00: 1.0, view_07: 0.778, view_08: 1.0, view_10: 0.444, view_13: 0.125, view_14: 1.0, view_20: 0.444}
  clutter:
  - kind: cube
    position: [0.1297, 0.0356, 0.0319]
    colour: [0.934, 0.126, 0.502]
    material: clutter_brick
  - kind: soup_can
    position: [-0.1192, -0.0322, 0.0281]
    colour: [0.677, 0.934, 0.72]
    material: clutter_plain
  - kind: cracker_box
    position: [-0.0012, -0.1802, 0.0549]
    colour: [0.734, 0.451, 0.126]
    material: clutter_dots
  lighting: {key_diffuse: 0.7849, fill_diffuse: 0.1901, ambient: 0.1704, key_azimuth_deg: 26.3086}
  materials: {plate: plate_walnut, floor: floor_carpet, leg: leg_birch}
  noise_std: 3.428
- trial: trial_0009
  label: failure
  fine_label: rim
  intent: success
  offset_mm: [2.095, 1.841]
  tilt0_deg: 3.204
  tilt_dir_deg: 131.84
  yaw_deg: 3.28
  depth_mm: 0.595
  tilt_deg: 4.032
  tip_mm: [3.289, 0.52, -0.595]
  leg_gap_mm: 27.342
  settled: true
  occluded: []
  occlusion: {}
  clutter:
  - kind: ball
    position: [-0.0073, -0.1626, -0.0144]
    colour: [0.385, 0.905, 0.3]
    material: clutter_plain
  - kind: pear
    position: [-0.1531, -0.0414, -0.0184]
    colour: [0.603, 0.809, 0.963]
    material: clutter_checks
  lighting: {key_diffuse: 0.574, fill_diffuse: 0.2357, ambient: 0.1072, key_azimuth_deg: 259.9797}
  materials: {plate: plate_walnut, floor: floor_tiles, leg: leg_white}
  noise_std: 2.981
- trial: trial_0010
  label: success
  fine_label: success
  intent: success
  offset_mm: [1.614, 0.696]
  tilt0_deg: 1.846
  tilt_dir_deg: 285.81
  yaw_deg: -6.22
  depth_mm: 30.154
  tilt_deg: 0.347
  tip_mm: [1.611, 0.869, -30.154]
  leg_gap_mm: -0.296
  settled: true
  occluded: [view_06, view_09]
  occlusion: {view_06: 1.0, view_09: 1.0, view_10: 0.125, view_12: 0.125, view_16: 0.222}
  clutter:
  - kind: cracker_box
    position: [0.1183, -0.5942, -0.0201]
    colour: [0.763, 0.745, 0.41]
    material: clutter_plain
  - kind: soup_can
    position: [0.1282, -0.0492, 0.0499]
    colour: [0.978, 0.152, 0.303]
    material: clutter_speckle
  - kind: cube
    position: [-0.1635, -0.0431, -0.0181]
    colour: [0.511, 0.698, 0.166]
    material: clutter_speckle
  - kind: sugar_box
    position: [-0.0639, 0.1012, 0.0879]
    colour: [0.438, 0.229, 0.23]
    material: clutter_plain
  lighting: {key_diffuse: 0.7205, fill_diffuse: 0.1349, ambient: 0.1777, key_azimuth_deg: 316.9597}
  materials: {plate: plate_white, floor: floor_boards, leg: leg_black}
  noise_std: 2.321
- trial: trial_0011
  label: success
  fine_label: success
  intent: success
  offset_mm: [-1.788, 2.891]
  tilt0_deg: 1.838
  tilt_dir_deg: 122.19
  yaw_deg: 8.52
  depth_mm: 30.153
  tilt_deg: 0.407
  tip_mm: [-1.679, 1.815, -30.153]
  leg_gap_mm: -0.344
  settled: true
  occluded: [view_06]
  occlusion: {view_06: 1.0, view_12: 0.333}
  clutter:
  - kind: mug
    position: [-0.0664, 0.11, 0.0449]
    colour: [0.285, 0.851, 0.357]
    material: clutter_dots
  - kind: ball
    position: [0.1124, 0.1413, 0.0356]
    colour: [0.116, 0.776, 0.394]
    material: clutter_speckle
  lighting: {key_diffuse: 0.8152, fill_diffuse: 0.1735, ambient: 0.1046, key_azimuth_deg: 275.1772}
  materials: {plate: plate_walnut, floor: floor_gravel, leg: leg_white}
  noise_std: 3.226
- trial: trial_0012
  label: success
  fine_label: success
  intent: success
  offset_mm: [-0.029, 0.015]
  tilt0_deg: 3.726
  tilt_dir_deg: 219.82
  yaw_deg: -6.1
  depth_mm: 29.947
  tilt_deg: 1.328
  tip_mm: [0.581, 0.349, -29.947]
  leg_gap_mm: -0.595
  settled: true
  occluded: [view_03, view_05, view_11, view_13]
  occlusion: {view_03: 1.0, view_05: 1.0, view_11: 0.556, view_13: 0.667, view_14: 0.111, view_20: 0.333}
  clutter:
  - kind: soup_can
    position: [0.0429, -0.1433, -0.0001]
    colour: [0.445, 0.237, 0.387]
    material: clutter_stripes
  - kind: cube
    position: [-0.0755, -0.0899, 0.0319]
    colour: [0.682, 0.386, 0.615]
    material: clutter_dots
  - kind: sugar_box
    position: [0.0768, 0.0883, 0.0879]
    colour: [0.567, 0.46, 0.386]
    material: clutter_speckle
  lighting: {key_diffuse: 0.5794, fill_diffuse: 0.2993, ambient: 0.1914, key_azimuth_deg: 325.0906}
  materials: {plate: plate_birch, floor: floor_boards, leg: leg_white}
  noise_std: 4.572
- trial: trial_0013
  label: failure
  fine_label: rim
  intent: failure
  offset_mm: [0.001, -3.884]
  tilt0_deg: 2.227
  tilt_dir_deg: 208.77
  yaw_deg: -1.78
  depth_mm: 0.37
  tilt_deg: 2.279
  tip_mm: [1.079, -3.301, -0.37]
  leg_gap_mm: 28.58
  settled: true
  occluded: []
  occlusion: {}
  clutter:
  - kind: bottle
    position: [-0.0616, 0.1796, 0.0949]
    colour: [0.979, 0.842, 0.161]
    material: clutter_plain
  - kind: cube
    position: [-0.1074, -0.1602, -0.0181]
    colour: [0.268, 0.846, 0.618]
    material: clutter_plain
  - kind: soup_can
    position: [0.0581, -0.173, -0.0001]
    colour: [0.447, 0.836, 0.702]
    material: clutter_checks
  lighting: {key_diffuse: 0.7296, fill_diffuse: 0.2177, ambient: 0.2442, key_azimuth_deg: 271.716}
  materials: {plate: plate_white, floor: floor_carpet, leg: leg_birch}
  noise_std: 4.348
- trial: trial_0014
  label: failure
  fine_label: rim
  intent: failure
  offset_mm: [-5.429, 7.903]
  tilt0_deg: 4.479
  tilt_dir_deg: 333.9
  yaw_deg: -1.99
  depth_mm: 0.106
  tilt_deg: 4.855
  tip_mm: [-7.646, 8.986, -0.106]
  leg_gap_mm: 27.558
  settled: true
  occluded: []
  occlusion: {view_01: 0.333, view_09: 0.333, view_10: 0.222, view_11: 0.222}
  clutter:
  - kind: soup_can
    position: [-0.1674, -0.0446, -0.0001]
    colour: [0.983, 0.287, 0.211]
    material: clutter_speckle
  - kind: pear
    position: [0.0518, 0.0896, 0.0316]
    colour: [0.668, 0.334, 0.339]
    material: clutter_plain
  - kind: cube
    position: [0.0883, -0.0344, 0.0319]
    colour: [0.282, 0.272, 0.973]
    material: clutter_stripes
  lighting: {key_diffuse: 0.5284, fill_diffuse: 0.2591, ambient: 0.2923, key_azimuth_deg: 252.1832}
  materials: {plate: plate_birch, floor: floor_tiles, leg: leg_birch}
  noise_std: 4.573
- trial: trial_0015
  label: success
  fine_label: success
  intent: success
  offset_mm: [-0.416, 0.135]
  tilt0_deg: 0.924
  tilt_dir_deg: 16.47
  yaw_deg: 4.99
  depth_mm: 30.152
  tilt_deg: 0.149
  tip_mm: [-0.473, 0.104, -30.152]
  leg_gap_mm: -0.219
  settled: true
  occluded: [view_02, view_04, view_09, view_10, view_12]
  occlusion: {view_00: 0.125, view_02: 1.0, view_04: 0.5, view_06: 0.111, view_09: 1.0, view_10: 0.667, view_12: 0.889, view_14: 0.125,
    view_19: 0.222}
  clutter:
  - kind: mug
    position: [0.0752, -0.0362, 0.0449]
    colour: [0.839, 0.949, 0.329]
    material: clutter_dots
  - kind: cube
    position: [-0.1559, -0.0399, -0.0181]
    colour: [0.916, 0.35, 0.167]
    material: clutter_stripes
  - kind: soup_can
    position: [-0.0847, 0.0453, 0.0499]
    colour: [0.403, 0.576, 0.679]
    material: clutter_dots
  - kind: bottle
    position: [0.2164, 0.1275, 0.0949]
    colour: [0.225, 0.941, 0.6]
    material: clutter_stripes
  lighting: {key_diffuse: 0.4636, fill_diffuse: 0.1076, ambient: 0.2462, key_azimuth_deg: 295.8507}
  materials: {plate: plate_birch, floor: floor_tiles, leg: leg_black}
  noise_std: 3.158
- trial: trial_0016
  label: success
  fine_label: success
  intent: success
  offset_mm: [-0.42, 1.171]
  tilt0_deg: 1.12
  tilt_dir_deg: 83.4
  yaw_deg: -2.91
  depth_mm: 30.106
  tilt_deg: 0.168
  tip_mm: [-0.431, 1.094, -30.106]
  leg_gap_mm: -0.17
  settled: true
  occluded: [view_05, view_11]
  occlusion: {view_05: 1.0, view_11: 1.0}
  clutter:
  - kind: cracker_box
    position: [0.103, 0.1211, 0.1049]
    colour: [0.63, 0.487, 0.915]
    material: clutter_dots
  lighting: {key_diffuse: 0.5478, fill_diffuse: 0.1749, ambient: 0.29, key_azimuth_deg: 87.3253}
  materials: {plate: plate_oak, floor: floor_boards, leg: leg_black}
  noise_std: 4.114
- trial: trial_0017
  label: failure
  fine_label: failure
  intent: failure
  offset_mm: [-8.892, -0.365]
  tilt0_deg: 2.666
  tilt_dir_deg: 320.78
  yaw_deg: -1.08
  depth_mm: 0.403
  tilt_deg: 2.918
  tip_mm: [-10.032, 0.564, -0.403]
  leg_gap_mm: 28.131
  settled: true
  occluded: [view_03, view_05, view_11, view_13, view_20]
  occlusion: {view_01: 0.333, view_03: 1.0, view_05: 1.0, view_07: 0.444, view_11: 0.778, view_13: 1.0, view_15: 0.111, view_20: 0.556}
  clutter:
  - kind: cube
    position: [-0.1502, 0.043, -0.0181]
    colour: [0.715, 0.638, 0.561]
    material: clutter_speckle
  - kind: ball
    position: [-0.1786, -0.1185, -0.0144]
    colour: [0.242, 0.943, 0.216]
    material: clutter_dots
  - kind: mug
    position: [-0.0858, -0.0647, 0.0449]
    colour: [0.539, 0.606, 0.725]
    material: clutter_stripes
  - kind: cracker_box
    position: [0.09, 0.126, 0.1049]
    colour: [0.266, 0.127, 0.918]
    material: clutter_speckle
  lighting: {key_diffuse: 0.7818, fill_diffuse: 0.1459, ambient: 0.2512, key_azimuth_deg: 357.4992}
  materials: {plate: plate_birch, floor: floor_gravel, leg: leg_white}
  noise_std: 4.052
- trial: trial_0018
  label: success
  fine_label: success
  intent: success
  offset_mm: [-0.198, -1.12]
  tilt0_deg: 3.72
  tilt_dir_deg: 6.44
  yaw_deg: 1.24
  depth_mm: 29.862
  tilt_deg: 1.802
  tip_mm: [-0.895, -1.172, -29.862]
  leg_gap_mm: -0.525
  settled: true
  occluded: [view_05]
  occlusion: {view_05: 1.0, view_11: 0.375, view_15: 0.111}
  clutter:
  - kind: sugar_box
    position: [0.0764, 0.0978, 0.0879]
    colour: [0.492, 0.783, 0.791]
    material: clutter_brick
  - kind: soup_can
    position: [-0.0495, -0.1405, -0.0001]
    colour: [0.691, 0.702, 0.702]
    material: clutter_brick
  - kind: ball
    position: [-0.2061, -0.0362, -0.0144]
    colour: [0.164, 0.719, 0.283]
    material: clutter_dots
  lighting: {key_diffuse: 0.7144, fill_diffuse: 0.2701, ambient: 0.1855, key_azimuth_deg: 265.5181}
  materials: {plate: plate_walnut, floor: floor_boards, leg: leg_black}
  noise_std: 3.739
- trial: trial_0019
  label: failure
  fine_label: failure
  intent: failure
  offset_mm: [11.212, -7.551]
  tilt0_deg: 3.877
  tilt_dir_deg: 207.11
  yaw_deg: -1.7
  depth_mm: 0.376
  tilt_deg: 4.196
  tip_mm: [13.12, -6.725, -0.376]
  leg_gap_mm: 27.56
  settled: true
  occluded: [view_00, view_01, view_11]
  occlusion: {view_00: 1.0, view_01: 1.0, view_05: 0.111, view_06: 0.333, view_10: 0.222, view_11: 0.556}
  clutter:
  - kind: mug
    position: [-0.0073, 0.0998, 0.045]
    colour: [0.358, 0.974, 0.895]
    material: clutter_stripes
  - kind: bottle
    position: [0.108, -0.0014, 0.0298]
    colour: [0.383, 0.875, 0.496]
    material: clutter_stripes
  lighting: {key_diffuse: 0.8002, fill_diffuse: 0.1266, ambient: 0.1146, key_azimuth_deg: 237.3852}
  materials: {plate: plate_walnut, floor: floor_gravel, leg: leg_white}
  noise_std: 3.967
- trial: trial_0020
  label: failure
  fine_label: rim
  intent: failure
  offset_mm: [1.048, 4.772]
  tilt0_deg: 2.604
  tilt_dir_deg: 30.21
  yaw_deg: 2.4
  depth_mm: 0.356
  tilt_deg: 2.697
  tip_mm: [-0.194, 4.057, -0.356]
  leg_gap_mm: 28.392
  settled: true
  occluded: []
  occlusion: {}
  clutter:
  - kind: cube
    position: [-0.0905, 0.0969, 0.0317]
    colour: [0.867, 0.946, 0.524]
    material: clutter_brick
  lighting: {key_diffuse: 0.5531, fill_diffuse: 0.207, ambient: 0.2447, key_azimuth_deg: 350.3849}
  materials: {plate: plate_white, floor: floor_carpet, leg: leg_white}
  noise_std: 2.281
- trial: trial_0021
  label: success
  fine_label: success
  intent: success
  offset_mm: [0.011, 0.721]
  tilt0_deg: 0.138
  tilt_dir_deg: 300.22
  yaw_deg: 5.86
  depth_mm: 30.107
  tilt_deg: 0.018
  tip_mm: [0.006, 0.726, -30.107]
  leg_gap_mm: -0.116
  settled: true
  occluded: [view_05, view_09, view_10, view_11]
  occlusion: {view_00: 0.125, view_05: 1.0, view_09: 1.0, view_10: 0.667, view_11: 0.667, view_15: 0.111}
  clutter:
  - kind: cube
    position: [0.0834, -0.0308, 0.0319]
    colour: [0.125, 0.847, 0.631]
    material: clutter_plain
  - kind: cracker_box
    position: [-0.2833, 0.0321, -0.0201]
    colour: [0.677, 0.591, 0.887]
    material: clutter_dots
  - kind: soup_can
    position: [0.0176, -0.1507, -0.0162]
    colour: [0.542, 0.518, 0.782]
    material: clutter_plain
  - kind: ball
    position: [0.0491, 0.0592, 0.0356]
    colour: [0.723, 0.891, 0.154]
    material: clutter_stripes
  lighting: {key_diffuse: 0.8106, fill_diffuse: 0.2194, ambient: 0.1556, key_azimuth_deg: 61.6867}
  materials: {plate: plate_walnut, floor: floor_boards, leg: leg_black}
  noise_std: 2.162
- trial: trial_0022
  label: success
  fine_label: success
  intent: success
  offset_mm: [-0.775, -1.836]
  tilt0_deg: 2.802
  tilt_dir_deg: 290.08
  yaw_deg: -4.77
  depth_mm: 30.124
  tilt_deg: 0.57
  tip_mm: [-0.838, -1.543, -30.124]
  leg_gap_mm: -0.381
  settled: true
  occluded: [view_06, view_09, view_13]
  occlusion: {view_06: 0.556, view_09: 1.0, view_10: 0.375, view_12: 0.444, view_13: 1.0}
  clutter:
  - kind: soup_can
    position: [0.0917, -0.0493, 0.0499]
    colour: [0.113, 0.681, 0.701]
    material: clutter_plain
  - kind: pear
    position: [-0.0555, 0.082, 0.0316]
    colour: [0.755, 0.696, 0.57]
    material: clutter_dots
  - kind: bottle
    position: [-0.1776, -0.1297, 0.0449]
    colour: [0.961, 0.666, 0.648]
    material: clutter_brick
  lighting: {key_diffuse: 0.4864, fill_diffuse: 0.2644, ambient: 0.1895, key_azimuth_deg: 312.3852}
  materials: {plate: plate_birch, floor: floor_carpet, leg: leg_black}
  noise_std: 4.302
- trial: trial_0023
  label: failure
  fine_label: rim
  intent: failure
  offset_mm: [5.025, -3.59]
  tilt0_deg: 0.243
  tilt_dir_deg: 21.92
  yaw_deg: 6.3
  depth_mm: 0.259
  tilt_deg: 0.356
  tip_mm: [4.903, -3.643, -0.259]
  leg_gap_mm: 29.584
  settled: true
  occluded: []
  occlusion: {view_01: 0.333, view_05: 0.333, view_11: 0.444}
  clutter:
  - kind: cube
    position: [0.1657, 0.1128, 0.0319]
    colour: [0.503, 0.755, 0.136]
    material: clutter_dots
  - kind: ball
    position: [0.0512, 0.0654, 0.0356]
    colour: [0.667, 0.315, 0.144]
    material: clutter_stripes
  - kind: soup_can
    position: [-0.0928, 0.1425, 0.0338]
    colour: [0.934, 0.797, 0.263]
    material: clutter_stripes
  lighting: {key_diffuse: 0.782, fill_diffuse: 0.2646, ambient: 0.2427, key_azimuth_deg: 205.6294}
  materials: {plate: plate_white, floor: floor_boards, leg: leg_white}
  noise_std: 3.959
- trial: trial_0024
  label: failure
  fine_label: rim
  intent: failure
  offset_mm: [0.245, -0.679]
  tilt0_deg: 6.263
  tilt_dir_deg: 348.32
  yaw_deg: 5.72
  depth_mm: 1.051
  tilt_deg: 7.745
  tip_mm: [-2.893, -0.034, -1.051]
  leg_gap_mm: 25.332
  settled: false
  occluded: [view_01]
  occlusion: {view_01: 1.0}
  clutter:
  - kind: mug
    position: [-0.0211, 0.1491, 0.0449]
    colour: [0.662, 0.666, 0.766]
    material: clutter_brick
  - kind: soup_can
    position: [-0.1505, -0.2056, -0.0001]
    colour: [0.76, 0.84, 0.435]
    material: clutter_brick
  - kind: pear
    position: [-0.1555, -0.0279, -0.0174]
    colour: [0.819, 0.291, 0.935]
    material: clutter_plain
  - kind: bottle
    position: [0.0474, -0.1908, -0.0202]
    colour: [0.694, 0.756, 0.119]
    material: clutter_brick
  lighting: {key_diffuse: 0.6765, fill_diffuse: 0.1415, ambient: 0.2792, key_azimuth_deg: 147.0634}
  materials: {plate: plate_birch, floor: floor_tiles, leg: leg_birch}
  noise_std: 2.964
- trial: trial_0025
  label: success
  fine_label: success
  intent: success
  offset_mm: [0.225, 0.39]
  tilt0_deg: 2.293
  tilt_dir_deg: 198.93
  yaw_deg: -9.09
  depth_mm: 30.078
  tilt_deg: 0.79
  tip_mm: [0.613, 0.48, -30.078]
  leg_gap_mm: -0.438
  settled: true
  occluded: [view_04, view_06, view_12, view_14, view_16]
  occlusion: {view_01: 0.375, view_02: 0.375, view_04: 1.0, view_06: 1.0, view_11: 0.125, view_12: 0.556, view_14: 0.667,
    view_16: 1.0}
  clutter:
  - kind: soup_can
    position: [-0.1612, -0.0891, -0.0001]
    colour: [0.958, 0.988, 0.323]
    material: clutter_stripes
  - kind: cracker_box
    position: [-0.0725, 0.1102, 0.1049]
    colour: [0.74, 0.971, 0.906]
    material: clutter_brick
  - kind: pear
    position: [0.0518, -0.0985, 0.0316]
    colour: [0.889, 0.105, 0.359]
    material: clutter_speckle
  - kind: ball
    position: [0.1995, -0.0434, 0.0356]
    colour: [0.603, 0.735, 0.199]
    material: clutter_plain
  lighting: {key_diffuse: 0.6904, fill_diffuse: 0.2791, ambient: 0.121, key_azimuth_deg: 349.3833}
  materials: {plate: plate_walnut, floor: floor_boards, leg: leg_black}
  noise_std: 2.348
- trial: trial_0026
  label: success
  fine_label: success
  intent: success
  offset_mm: [-0.815, -0.134]
  tilt0_deg: 0.244
  tilt_dir_deg: 178.61
  yaw_deg: 7.64
  depth_mm: 30.106
  tilt_deg: 0.093
  tip_mm: [-0.771, -0.134, -30.106]
  leg_gap_mm: -0.143
  settled: true
  occluded: [view_03, view_13, view_20]
  occlusion: {view_03: 1.0, view_13: 0.889, view_20: 0.556}
  clutter:
  - kind: cube
    position: [-0.0696, -0.0842, 0.0318]
    colour: [0.667, 0.558, 0.625]
    material: clutter_plain
  lighting: {key_diffuse: 0.4504, fill_diffuse: 0.2232, ambient: 0.18, key_azimuth_deg: 203.7524}
  materials: {plate: plate_birch, floor: floor_boards, leg: leg_white}
  noise_std: 2.207
- trial: trial_0027
  label: success
  fine_label: success
  intent: failure
  offset_mm: [3.24, -2.068]
  tilt0_deg: 3.22
  tilt_dir_deg: 316.22
  yaw_deg: 1.19
  depth_mm: 30.028
  tilt_deg: 1.068
  tip_mm: [1.429, -1.686, -30.028]
  leg_gap_mm: -0.543
  settled: true
  occluded: [view_05, view_11]
  occlusion: {view_05: 1.0, view_06: 0.111, view_11: 0.556, view_12: 0.25}
  clutter:
  - kind: mug
    position: [-0.1711, -0.0846, -0.0051]
    colour: [0.676, 0.38, 0.921]
    material: clutter_plain
  - kind: soup_can
    position: [0.0607, 0.0779, 0.0499]
    colour: [0.732, 0.55, 0.486]
    material: clutter_checks
  - kind: ball
    position: [0.0788, -0.182, -0.0144]
    colour: [0.248, 0.175, 0.496]
    material: clutter_speckle
  - kind: cube
    position: [-0.0692, 0.1094, 0.0319]
    colour: [0.179, 0.192, 0.309]
    material: clutter_checks
  lighting: {key_diffuse: 0.4688, fill_diffuse: 0.2337, ambient: 0.2617, key_azimuth_deg: 184.37}
  materials: {plate: plate_white, floor: floor_gravel, leg: leg_birch}
  noise_std: 3.364
- trial: trial_0028
  label: failure
  fine_label: rim
  intent: failure
  offset_mm: [5.084, 7.439]
  tilt0_deg: 0.001
  tilt_dir_deg: 52.77
  yaw_deg: 0.85
  depth_mm: 0.254
  tilt_deg: 0.192
  tip_mm: [5.086, 7.44, -0.254]
  leg_gap_mm: 29.658
  settled: true
  occluded: [view_08]
  occlusion: {view_08: 0.889, view_14: 0.222, view_20: 0.111}
  clutter:
  - kind: pear
    position: [0.1307, -0.0497, 0.0316]
    colour: [0.917, 0.712, 0.768]
    material: clutter_brick
  - kind: ball
    position: [-0.0821, 0.1285, 0.0356]
    colour: [0.715, 0.675, 0.129]
    material: clutter_brick
  - kind: sugar_box
    position: [-0.0041, -0.149, 0.0379]
    colour: [0.567, 0.574, 0.955]
    material: clutter_dots
  lighting: {key_diffuse: 0.7787, fill_diffuse: 0.2944, ambient: 0.239, key_azimuth_deg: 269.3973}
  materials: {plate: plate_walnut, floor: floor_boards, leg: leg_white}
  noise_std: 4.368
- trial: trial_0029
  label: failure
  fine_label: tilted
  intent: failure
  offset_mm: [-1.779, -0.646]
  tilt0_deg: 4.755
  tilt_dir_deg: 8.46
  yaw_deg: 0.52
  depth_mm: 29.652
  tilt_deg: 2.539
  tip_mm: [-1.133, -0.754, -29.652]
  leg_gap_mm: -0.628
  settled: true
  occluded: [view_12]
  occlusion: {view_02: 0.125, view_06: 0.444, view_12: 0.667}
  clutter:
  - kind: pear
    position: [-0.0692, 0.0733, 0.0316]
    colour: [0.596, 0.888, 0.728]
    material: clutter_dots
  - kind: soup_can
    position: [0.0623, -0.24, -0.0001]
    colour: [0.171, 0.581, 0.521]
    material: clutter_dots
  lighting: {key_diffuse: 0.772, fill_diffuse: 0.1986, ambient: 0.2852, key_azimuth_deg: 235.6607}
  materials: {plate: plate_birch, floor: floor_tiles, leg: leg_birch}
  noise_std: 2.422
- trial: trial_0030
  label: failure
  fine_label: rim
  intent: failure
  offset_mm: [-2.72, -3.918]
  tilt0_deg: 1.566
  tilt_dir_deg: 295.8
  yaw_deg: -1.31
  depth_mm: 0.234
  tilt_deg: 1.584
  tip_mm: [-3.099, -3.144, -0.234]
  leg_gap_mm: 28.978
  settled: true
  occluded: [view_02, view_06, view_12]
  occlusion: {view_02: 1.0, view_04: 0.111, view_06: 1.0, view_12: 1.0}
  clutter:
  - kind: cube
    position: [-0.1471, -0.0288, -0.0181]
    colour: [0.857, 0.498, 0.215]
    material: clutter_stripes
  - kind: ball
    position: [0.0869, -0.0521, 0.0356]
    colour: [0.523, 0.482, 0.755]
    material: clutter_stripes
  - kind: cracker_box
    position: [-0.0909, 0.1193, 0.0795]
    colour: [0.178, 0.623, 0.834]
    material: clutter_plain
  lighting: {key_diffuse: 0.5408, fill_diffuse: 0.2581, ambient: 0.2394, key_azimuth_deg: 183.0407}
  materials: {plate: plate_walnut, floor: floor_carpet, leg: leg_white}
  noise_std: 4.116
- trial: trial_0031
  label: failure
  fine_label: rim
  intent: success
  offset_mm: [3.427, 0.294]
  tilt0_deg: 3.544
  tilt_dir_deg: 125.72
  yaw_deg: -0.73
  depth_mm: 0.545
  tilt_deg: 4.268
  tip_mm: [4.583, -1.295, -0.545]
  leg_gap_mm: 27.269
  settled: false
  occluded: [view_01, view_04]
  occlusion: {view_01: 1.0, view_04: 0.556, view_11: 0.444}
  clutter:
  - kind: ball
    position: [0.0509, -0.1317, 0.0177]
    colour: [0.611, 0.286, 0.986]
    material: clutter_checks
  - kind: bottle
    position: [0.0078, 0.1218, 0.095]
    colour: [0.238, 0.999, 0.489]
    material: clutter_stripes
  lighting: {key_diffuse: 0.8396, fill_diffuse: 0.2516, ambient: 0.2606, key_azimuth_deg: 278.1318}
  materials: {plate: plate_oak, floor: floor_gravel, leg: leg_black}
  noise_std: 2.872
- trial: trial_0032
  label: failure
  fine_label: rim
  intent: success
  offset_mm: [-3.285, -0.432]
  tilt0_deg: 0.311
  tilt_dir_deg: 33.22
  yaw_deg: -7.98
  depth_mm: 0.468
  tilt_deg: 0.807
  tip_mm: [-3.44, -0.525, -0.468]
  leg_gap_mm: 29.172
  settled: true
  occluded: []
  occlusion: {view_03: 0.444, view_13: 0.444}
  clutter:
  - kind: cube
    position: [-0.0938, -0.0577, 0.0318]
    colour: [0.331, 0.169, 0.825]
    material: clutter_checks
  lighting: {key_diffuse: 0.8316, fill_diffuse: 0.2898, ambient: 0.1475, key_azimuth_deg: 17.4959}
  materials: {plate: plate_walnut, floor: floor_gravel, leg: leg_birch}
  noise_std: 4.813
- trial: trial_0033
  label: success
  fine_label: success
  intent: success
  offset_mm: [1.262, -1.251]
  tilt0_deg: 0.444
  tilt_dir_deg: 335.24
  yaw_deg: -5.06
  depth_mm: 30.137
  tilt_deg: 0.037
  tip_mm: [1.253, -1.243, -30.137]
  leg_gap_mm: -0.155
  settled: true
  occluded: [view_08, view_14, view_20]
  occlusion: {view_03: 0.125, view_04: 0.25, view_08: 1.0, view_14: 1.0, view_20: 1.0}
  clutter:
  - kind: cracker_box
    position: [-0.0099, -0.1473, 0.0549]
    colour: [0.442, 0.537, 0.641]
    material: clutter_speckle
  lighting: {key_diffuse: 0.7336, fill_diffuse: 0.1228, ambient: 0.2407, key_azimuth_deg: 154.6282}
  materials: {plate: plate_white, floor: floor_gravel, leg: leg_white}
  noise_std: 3.429
- trial: trial_0034
  label: failure
  fine_label: rim
  intent: success
  offset_mm: [-1.088, 3.026]
  tilt0_deg: 1.484
  tilt_dir_deg: 314.83
  yaw_deg: -2.59
  depth_mm: 0.51
  tilt_deg: 2.046
  tip_mm: [-1.666, 3.62, -0.51]
  leg_gap_mm: 28.473
  settled: true
  occluded: [view_08]
  occlusion: {view_08: 0.889}
  clutter:
  - kind: sugar_box
    position: [-0.0368, -0.178, 0.0379]
    colour: [0.968, 0.549, 0.352]
    material: clutter_stripes
  lighting: {key_diffuse: 0.5174, fill_diffuse: 0.2978, ambient: 0.1222, key_azimuth_deg: 48.2126}
  materials: {plate: plate_oak, floor: floor_boards, leg: leg_black}
  noise_std: 3.042
- trial: trial_0035
  label: success
  fine_label: success
  intent: success
  offset_mm: [-0.061, -1.384]
  tilt0_deg: 0.919
  tilt_dir_deg: 35.24
  yaw_deg: -5.77
  depth_mm: 30.159
  tilt_deg: 0.155
  tip_mm: [-0.09, -1.448, -30.159]
  leg_gap_mm: -0.231
  settled: true
  occluded: []
  occlusion: {view_10: 0.125}
  clutter:
  - kind: sugar_box
    position: [0.1674, -0.0644, 0.0198]
    colour: [0.334, 0.398, 0.456]
    material: clutter_plain
  lighting: {key_diffuse: 0.4594, fill_diffuse: 0.2825, ambient: 0.2125, key_azimuth_deg: 332.3535}
  materials: {plate: plate_oak, floor: floor_gravel, leg: leg_birch}
  noise_std: 4.271
- trial: trial_0036
  label: success
  fine_label: success
  intent: success
  offset_mm: [0.121, 0.176]
  tilt0_deg: 2.19
  tilt_dir_deg: 133.7
  yaw_deg: -2.27
  depth_mm: 30.113
  tilt_deg: 0.558
  tip_mm: [0.341, 0.009, -30.113]
  leg_gap_mm: -0.384
  settled: true
  occluded: [view_02, view_05, view_11, view_12]
  occlusion: {view_00: 0.375, view_01: 0.375, view_02: 1.0, view_05: 1.0, view_11: 0.5, view_12: 0.667}
  clutter:
  - kind: cracker_box
    position: [0.1422, -0.5032, -0.0201]
    colour: [0.881, 0.622, 0.926]
    material: clutter_dots
  - kind: cube
    position: [0.0572, 0.0674, 0.0319]
    colour: [0.154, 0.886, 0.445]
    material: clutter_checks
  - kind: soup_can
    position: [-0.0934, 0.0349, 0.0499]
    colour: [0.744, 0.329, 0.492]
    material: clutter_checks
  lighting: {key_diffuse: 0.7999, fill_diffuse: 0.2982, ambient: 0.2396, key_azimuth_deg: 39.2536}
  materials: {plate: plate_white, floor: floor_gravel, leg: leg_white}
  noise_std: 4.335
- trial: trial_0037
  label: success
  fine_label: success
  intent: success
  offset_mm: [-0.272, 0.651]
  tilt0_deg: 3.935
  tilt_dir_deg: 151.48
  yaw_deg: 2.35
  depth_mm: 29.876
  tilt_deg: 1.67
  tip_mm: [0.56, 0.395, -29.876]
  leg_gap_mm: -0.62
  settled: true
  occluded: []
  occlusion: {view_10: 0.125}
  clutter:
  - kind: ball
    position: [0.1174, -0.0459, 0.0356]
    colour: [0.915, 0.181, 0.257]
    material: clutter_checks
  lighting: {key_diffuse: 0.6571, fill_diffuse: 0.1593, ambient: 0.251, key_azimuth_deg: 296.1869}
  materials: {plate: plate_birch, floor: floor_gravel, leg: leg_birch}
  noise_std: 2.03
- trial: trial_0038
  label: failure
  fine_label: rim
  intent: failure
  offset_mm: [-0.389, 3.437]
  tilt0_deg: 1.853
  tilt_dir_deg: 66.67
  yaw_deg: -1.78
  depth_mm: -8.566
  tilt_deg: 1.389
  tip_mm: [0.032, 3.222, 8.566]
  leg_gap_mm: 37.929
  settled: true
  occluded: [view_07, view_08, view_14, view_20]
  occlusion: {view_00: 0.111, view_03: 0.111, view_04: 0.111, view_07: 1.0, view_08: 1.0, view_09: 0.111, view_10: 0.111,
    view_14: 1.0, view_20: 1.0}
  clutter:
  - kind: sugar_box
    position: [0.0772, 0.0552, 0.0198]
    colour: [0.145, 0.784, 0.864]
    material: clutter_speckle
  - kind: cracker_box
    position: [-0.0156, -0.157, 0.0549]
    colour: [0.82, 0.172, 0.939]
    material: clutter_brick
  - kind: bottle
    position: [-0.1425, -0.0381, 0.0449]
    colour: [0.25, 0.618, 0.334]
    material: clutter_checks
  lighting: {key_diffuse: 0.5305, fill_diffuse: 0.2155, ambient: 0.2254, key_azimuth_deg: 28.219}
  materials: {plate: plate_oak, floor: floor_boards, leg: leg_black}
  noise_std: 3.119
- trial: trial_0039
  label: success
  fine_label: success
  intent: success
  offset_mm: [0.559, -0.767]
  tilt0_deg: 2.144
  tilt_dir_deg: 192.13
  yaw_deg: -0.84
  depth_mm: 30.082
  tilt_deg: 0.743
  tip_mm: [0.93, -0.713, -30.082]
  leg_gap_mm: -0.381
  settled: true
  occluded: [view_00, view_02]
  occlusion: {view_00: 1.0, view_02: 1.0, view_10: 0.375, view_12: 0.333}
  clutter:
  - kind: cube
    position: [0.104, 0.046, 0.0319]
    colour: [0.769, 0.916, 0.413]
    material: clutter_brick
  - kind: bottle
    position: [-0.079, 0.1131, 0.0298]
    colour: [0.159, 0.133, 0.333]
    material: clutter_dots
  lighting: {key_diffuse: 0.6183, fill_diffuse: 0.1349, ambient: 0.111, key_azimuth_deg: 66.1511}
  materials: {plate: plate_white, floor: floor_carpet, leg: leg_white}
  noise_std: 4.883
