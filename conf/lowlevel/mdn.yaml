# A conditional mixture density network, p(future | observed prefix, h): the prefix in
# the agent's own frame in, for every homotopy class a class score and K Gaussian
# components over the unobserved points out (a smooth mean and a covariance low rank
# plus diagonal over a future basis). Component weights: P(h | p) from the high level
# times exp(class score), renormalised. Trained on every training track cut at every 5%
# of T (and at the validation horizons) by the exact
# log-likelihood of the future, with Lightning; the epoch with the best validation NLL
# is kept. Its naive twin (baseline.naive_mdn) is the same network with one class.
_target_: topotorch.lowlevel.mdn.ConditionalMDN
defaults:
  - mdn_schema
  - /baseline@_global_.baseline.naive_mdn: naive_mdn
  - _self_
n_components: 3
n_basis: 8              # smooth future functions per axis
rank: 2                 # low-rank part of each component's coefficient covariance
history: 8              # observed points the network reads (the last ones)
hidden_sizes: [128, 128]
frame: auto             # auto | heading | world: rotated to the heading? chosen on validation
absolute: true          # also read where the agent is (training and test share a scene)
objective: marginal     # marginal: log p(future | prefix) | joint: log p(future, own class | prefix)
train_step: 0.05        # training tracks are cut at every 5% of T (and at the validation horizons)
learning_rate: 0.003
weight_decay: 0.0001
batch_size: 512
windows_per_epoch: 20000  # windows drawn per epoch (null: every one, every epoch)
max_epochs: 150
patience: 10            # early stopping on the validation NLL
obs_noise: ${obs_noise}
random_state: ${seed}
trainer: ${trainer}        # the run's Lightning Trainer settings (conf/trainer/)
