# The paper's robustness campaign (the defaults; every field is optional).
# Units are SI. Generated from tensegrity_eval.campaigns.config.CAMPAIGN_SETTINGS; see
# docs/campaign.md.
campaign: robustness        # name, recorded with every trial (default: the analysis)
library: null               # gait library JSON, or a named one shipped with the package (current: the default
gaits: all                  # 'all' or a list of gait ids
samples: 50                 # robustness: size of the state library (hw: repeats per gait); [1, 100000]
sampler: lhs-iman-conover   # Latin hypercube with Iman-Conover rank correlation control, or plain Monte Carlo; one of lhs-iman-conover, random
correlation: identity       # target rank correlation: identity (independent: the paper gives none) or a 5x5 matrix in the paper's order
seed: 20261212              # seed of the samples; [0, 4294967295]
std_factor: 0.4             # std = std_factor x design value (paper: 0.4); [1e-06, 10]
parameters: {}              # per-parameter overrides {name: {mean, std, distribution}} (SI)
percentiles: [10, 50, 90]   # sensitivity: percentiles of each parameter (must include 50)
backend: sim                # the twin (sim nodes) or the robot (hw node); one of sim, hw
workers: 0                  # parallel sim nodes or worker processes (0 = one per core of this machine; [0, 64]
settle_timeout: 15.0        # per executor phase, after the slew time (the gait search, the transition model and the studies run with the campaign's); [1, 600] s
physics: pybullet           # the twin's physics engine (sim backend; one of pybullet, mujoco
poll: 0.2                   # the executor looks at the robot every poll s of sim time (the campaign's state rate; [0.001, 1] s
actuation: shared           # the actuation-length error: one factor shared by all actuators (the paper's), or each actuator's own, drawn with the same marginal (docs/parameters.md); one of shared, per_actuator
actuation_correlation: 0.0  # actuation per_actuator: correlation of the six actuators' errors (of their normal scores; [0, 1]
stroke_end: clipped         # clipped: an actuation is limited to the exact 156-256 mm end stops; one of clipped, uncertain
face_sensor: contact        # how the twin names the face it rests on, at the start and the end of a trial: contact (which nodes touch the ground) or imu (as a robot with an IMU does; one of contact, imu
model_form: {}              # robustness on the twin: model-form factors drawn per sample like a parameter, {factor: default | {distribution: uniform|loguniform, low, high} | {levels: [...]}} (SI
