# Fixed-order n-gram over letters with start/end markers and add-k smoothing.
_target_: topotorch.highlevel.ngram.NGram
defaults:
  - ngram_schema
  - _self_
n: 3
