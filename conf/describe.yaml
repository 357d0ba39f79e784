# python -m topotorch.cli.describe dataset=csv dataset.path=tracks.csv dataset.scene=scene.yaml
# The dataset exactly as train.py would build it (same group, same keys), described
# before any training: filter funnel, classes and split, lengths, rays, warnings, figure.
defaults:
  - describe_schema
  - dataset: toy
  - _self_

seed: 0                 # the split's seed, as in train.py
max_per_class: 200      # tracks drawn per class in describe.png
t_obs: null             # observed points of the constant-velocity line; null: the dataset's (ETH/UCY: obs_len), else T / 2

hydra:
  help:  # --help: the real config groups (no *_schema node, no scenes/ folder)
    template: |
      ${hydra.help.header}
      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      ${topotorch.config_groups:dataset}

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
  job:
    chdir: false
  callbacks:
    output_folder:  # a hydra.run.dir that is a file: one line, before Hydra's FileExistsError
      _target_: topotorch.pipeline.callbacks.OutputFolderCheck
  run:
    dir: outputs/describe/${hydra:runtime.choices.dataset}/${now:%Y-%m-%d_%H-%M-%S}
