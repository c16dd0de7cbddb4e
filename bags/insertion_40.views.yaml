frame_id: world
trigger_topic: /viewsel/task_done
outcome_topic: /viewsel/outcome
success_class: success
views:
- name: view_00
  topic: /viewsel/view_00/image
  pose:
    position:
    - 0.19130510050937627
    - 0.051260047189442125
    - 0.04283462019201309
    orientation:
    - -0.06915969744117015
    - -0.009105046900518679
    - 0.9890297515213483
    - -0.13020823697602701
  generic: false
- name: view_01
  topic: /viewsel/view_01/image
  pose:
    position:
    - 0.010365325262888692
    - 0.19778218815394097
    - 0.04283462019201309
    orientation:
    - 0.050599558266180046
    - 0.048017187886029856
    - -0.7236073955016902
    - 0.686677778543944
  generic: false
- name: view_02
  topic: /viewsel/view_02/image
  pose:
    position:
    - -0.18489897719246312
    - 0.0709760674590202
    - 0.04283462019201309
    orientation:
    - 0.012712107649239858
    - 0.06858839514326735
    - -0.18179160891117405
    - 0.9808597480273477
  generic: false
- name: view_03
  topic: /viewsel/view_03/image
  pose:
    position:
    - -0.12463917765292257
    - -0.15391656607646104
    - 0.04283462019201309
    orientation:
    - -0.030030936021062403
    - 0.06296116668958493
    - 0.4294623934138819
    - 0.9003866319609622
  generic: false
- name: view_04
  topic: /viewsel/view_04/image
  pose:
    position:
    - 0.1078677290731206
    - -0.16610173672594228
    - 0.04283462019201309
    orientation:
    - -0.06130318284529238
    - 0.03328491253182877
    - 0.8766763583447144
    - 0.47599642550153165
  generic: false
- name: view_05
  topic: /viewsel/view_05/image
  pose:
    position:
    - 0.1649629071491911
    - 0.20371222497229177
    - 0.19354445963233474
    orientation:
    - -0.27141262955121653
    - -0.1294571835611999
    - 0.8608108851803704
    - -0.410585730511282
  generic: false
- name: view_06
  topic: /viewsel/view_06/image
  pose:
    position:
    - -0.14276549725828583
    - 0.21983958726960123
    - 0.19354445963233474
    orientation:
    - 0.14348440649433333
    - 0.2642654024810531
    - -0.455074397857598
    - 0.8381427769533306
  generic: false
- name: view_07
  topic: /viewsel/view_07/image
  pose:
    position:
    - -0.25319683687559164
    - -0.0678438879669295
    - 0.19354445963233474
    orientation:
    - -0.03924998298777905
    - 0.2981332197038149
    - 0.12448504203688457
    - 0.945557770024429
  generic: false
- name: view_08
  topic: /viewsel/view_08/image
  pose:
    position:
    - -0.013718753774792657
    - -0.2617694159621037
    - 0.19354445963233474
    orientation:
    - -0.20699221302641493
    - 0.21812428017515925
    - 0.6564954269642366
    - 0.6918018332727522
  generic: false
- name: view_09
  topic: /viewsel/view_09/image
  pose:
    position:
    - 0.24471818075947888
    - -0.09393850831285996
    - 0.19354445963233474
    orientation:
    - -0.29567045309551915
    - 0.05479927939119763
    - 0.9377468722501245
    - 0.17380110969037194
  generic: false
- name: view_10
  topic: /viewsel/view_10/image
  pose:
    position:
    - 0.579555495773441
    - 0.0
    - 0.30529142706151247
    orientation:
    - -0.1305261922200516
    - 0.0
    - 0.9914448613738105
    - 0.0
  generic: false
- name: view_11
  topic: /viewsel/view_11/image
  pose:
    position:
    - 0.1790924973773913
    - 0.5511900308099994
    - 0.30529142706151247
    orientation:
    - 0.1055979077170728
    - 0.07672137082483886
    - -0.8020957418371265
    - 0.5827566679766814
  generic: false
- name: view_12
  topic: /viewsel/view_12/image
  pose:
    position:
    - -0.46887024526411175
    - 0.34065417330068143
    - 0.30529142706151247
    orientation:
    - 0.04033481160704699
    - 0.12413778565807382
    - -0.30637331115022126
    - 0.9429200959569076
  generic: false
- name: view_13
  topic: /viewsel/view_13/image
  pose:
    position:
    - -0.46887024526411186
    - -0.3406541733006813
    - 0.30529142706151247
    orientation:
    - -0.04033481160704698
    - 0.12413778565807383
    - 0.30637331115022126
    - 0.9429200959569076
  generic: false
- name: view_14
  topic: /viewsel/view_14/image
  pose:
    position:
    - 0.17909249737739116
    - -0.5511900308099994
    - 0.30529142706151247
    orientation:
    - -0.10559790771707281
    - 0.0767213708248389
    - 0.8020957418371265
    - 0.5827566679766814
  generic: false
- name: view_15
  topic: /viewsel/view_15/image
  pose:
    position:
    - 0.23201654229050836
    - 0.16856988517480867
    - 0.7095760221444959
    orientation:
    - -0.4391490275074296
    - -0.14268816861869027
    - 0.8435974329185412
    - -0.27410142164675194
  generic: false
- name: view_16
  topic: /viewsel/view_16/image
  pose:
    position:
    - -0.08862243320274679
    - 0.27275180369250746
    - 0.7095760221444959
    orientation:
    - 0.271409025126054
    - 0.37356247523620717
    - -0.5213718863658179
    - 0.7176068382358628
  generic: false
- name: view_17
  topic: /viewsel/view_17/image
  pose:
    position:
    - -0.2867882181755231
    - 3.512142734218271e-17
    - 0.7095760221444959
    orientation:
    - 2.827394806045067e-17
    - 0.4617486132350339
    - -5.4313748883036805e-17
    - 0.8870108331782217
  generic: false
- name: view_18
  topic: /viewsel/view_18/image
  pose:
    position:
    - -0.08862243320274685
    - -0.2727518036925074
    - 0.7095760221444959
    orientation:
    - -0.27140902512605397
    - 0.3735624752362072
    - 0.5213718863658178
    - 0.7176068382358629
  generic: false
- name: view_19
  topic: /viewsel/view_19/image
  pose:
    position:
    - 0.23201654229050833
    - -0.16856988517480873
    - 0.7095760221444959
    orientation:
    - -0.43914902750742957
    - 0.1426881686186903
    - 0.8435974329185412
    - 0.2741014216467521
  generic: false
- name: view_20
  topic: /viewsel/view_20/image
  pose:
    position:
    - -0.5122106946441958
    - -0.9969825684392252
    - 0.8242073441788362
    orientation:
    - -0.12096094779983382
    - 0.2095105073209991
    - 0.48514786313799807
    - 0.8403007481384851
  generic: true
