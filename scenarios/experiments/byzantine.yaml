# Byzantine FL clients (issue 23): what one, two or three lying clients do to the model every
# agent deploys, and to F2 and F3 at 100 % decentralized deployment, under the paper's
# aggregation rules and the robust ones. G10 (H = 42 s, 14.9 % of IIWFedAvg's weight) is the
# lone attacker: the heaviest machine is the best place to attack IIWFedAvg from. Each cell
# trains on F1 with its attack (the clean cells first: every attacked cell's model_distance is
# measured against its clean twin in the cache), three seeds.
experiment: byzantine
description: Aggregation rules x Byzantine attacks (0..3 attackers, G10 among them) x F2, F3, 3 seeds, 100 % decentralized
base: ../f2_full_decentral.yaml
seeds: 3
variants:
  fault:
    F2: {grid: {fault: F2}}
    F3: {grid: {fault: F3}}
  method:
    FedAvg: {federation: {strategy: fedavg}}
    IIWFedAvg: {}
    median: {federation: {strategy: median}}
    trimmed_mean: {federation: {strategy: trimmed_mean}}
    trimmed_mean_b034: {federation: {strategy: trimmed_mean, strategy_params: {beta: 0.34}}}
    multikrum: {federation: {strategy: multikrum}}
    bulyan: {federation: {strategy: bulyan}}
    iiw_median: {federation: {strategy: iiw_median}}
    iiw_multikrum: {federation: {strategy: iiw_multikrum}}
    iiw_clip: {federation: {strategy: iiw_clip}}
  attack:
    none: {}
    sign_flip_G10: {adversaries: [{gen: G10, attack: sign_flip}]}
    scale_G10: {adversaries: [{gen: G10, attack: scale, factor: 10}]}
    alie_G9_G10: {adversaries: [{gen: [G9, G10], attack: alie}]}
    sign_flip_3: {adversaries: [{gen: [G8, G9, G10], attack: sign_flip}]}
tables:
  - title: Pole slips against G1, F2 (none = synchronous)
    rows: method
    columns: attack
    value: pole_slips
    where: {fault: F2}
  - title: Pole slips against G1, F3 (none = synchronous)
    rows: method
    columns: attack
    value: pole_slips
    where: {fault: F3}
  - title: Average stability time (s), G2..G10, F2
    rows: method
    columns: attack
    value: average_stability_time_s
    where: {fault: F2}
  - title: Distance of the global model from the clean one (relative L2)
    rows: method
    columns: attack
    value: adversaries.model_distance
    digits: 3
    where: {fault: F2}
  - title: Recall of the liars (excluded / lying client-rounds), over the 20 rounds
    rows: method
    columns: attack
    value: adversaries.detection.recall
    digits: 2
    where: {fault: F2}
  - title: Honest client-rounds excluded (false positives)
    rows: method
    columns: attack
    value: adversaries.detection.false_positives
    digits: 0
    where: {fault: F2}
comparisons:
  - title: "bulyan - IIWFedAvg, distance of the global model from the clean one (relative L2)"
    axis: method
    a: bulyan
    b: IIWFedAvg
    value: adversaries.model_distance
    digits: 3
  - title: "iiw_clip - IIWFedAvg, distance of the global model from the clean one (relative L2)"
    axis: method
    a: iiw_clip
    b: IIWFedAvg
    value: adversaries.model_distance
    digits: 3
  - title: "median - FedAvg, distance of the global model from the clean one (relative L2)"
    axis: method
    a: median
    b: FedAvg
    value: adversaries.model_distance
    digits: 3
  - title: "bulyan - IIWFedAvg, largest angle spread (rad)"
    axis: method
    a: bulyan
    b: IIWFedAvg
    value: max_angle_spread_rad
  - title: "iiw_clip - IIWFedAvg, largest angle spread (rad)"
    axis: method
    a: iiw_clip
    b: IIWFedAvg
    value: max_angle_spread_rad
