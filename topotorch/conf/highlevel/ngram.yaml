# Fixed-order n-gram over letters with start/end markers and add-k smoothing.
defaults:
  - ngram_schema
  - _self_
n: 3
