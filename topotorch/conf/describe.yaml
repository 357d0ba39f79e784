# python -m topotorch.describe dataset=csv dataset.path=tracks.csv dataset.scene=scene.yaml
# The dataset exactly as train.py would build it (same group, same keys), described
# before any training: filter funnel, classes and split, lengths, rays, warnings, figure.
defaults:
  - describe_schema
  - dataset: toy
  - _self_

seed: 0                 # the split's seed, as in train.py
max_per_class: 200      # tracks drawn per class in describe.png

hydra:
  job:
    chdir: false
  run:
    dir: outputs/describe/${hydra:runtime.choices.dataset}/${now:%Y-%m-%d_%H-%M-%S}
