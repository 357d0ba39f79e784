# Variable-order Markov process (prediction suffix tree -> suffix automaton), the paper's model.
_target_: topotorch.highlevel.vomp.VOMP
defaults:
  - vomp_schema
  - _self_
epsilon: 0.001
max_context: 2
# word-level back-off: 'auto' (chosen on held-out words), a number >= 0
# (0: the training frequencies), or inf (the paper's VOMP alone)
word_concentration: auto
# 'auto' also scores beta on every training word, held out of one of this many refits
# (0: the validation words alone)
word_concentration_folds: 5
random_state: ${seed}
