# The paper's robustness campaign (the defaults; every field is optional).
# Units are SI. See tensegrity_eval.campaign for the schema and docs/campaign.md.
campaign: robustness
gaits: all                 # or a list of gait ids, e.g. [1, 4, 10]
samples: 50                # the state library
sampler: lhs-iman-conover  # Latin hypercube with Iman-Conover rank-correlation control
correlation: identity      # target rank correlation; identity = independent (the paper names
                           # none), or a 5x5 matrix: stiffness, prestress, mass, factor, slope
seed: 20261212
std_factor: 0.4            # std = 0.4 x design value (paper)
parameters: {}             # e.g. {slope: {mean: 0.0873, std: 0.0349}} or
                           # {tendon_stiffness: {distribution: lognormal}}
percentiles: [10, 50, 90]  # sensitivity analysis
backend: sim
workers: 2
settle_timeout: 15.0
