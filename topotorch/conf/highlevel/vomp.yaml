# Variable-order Markov process (prediction suffix tree -> suffix automaton), the paper's model.
defaults:
  - vomp_schema
  - _self_
epsilon: 0.001
max_context: 2
