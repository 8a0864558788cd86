campaign: rigcheck
gaits:
- 1
- 4
- 10
parameters:
  actuation_factor:
    mean: 0.6610255543954552
    std: 0.05514726615745685
  equivalent_node_mass:
    mean: 0.05623794643353204
    std: 5.623794643353204e-11
  initial_prestress:
    mean: 7.45796238434059
    std: 7.45796238434059e-09
  slope:
    mean: 0.11108017915064655
    std: 0.003964716821844892
  tendon_stiffness:
    mean: 124.22469980718304
    std: 1.2422469980718305e-07
physics: mujoco
sampler: random
samples: 60
seed: 3502
