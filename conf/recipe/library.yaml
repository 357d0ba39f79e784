# @package _global_
# The library's defaults (conf/train.yaml's lowlevel, gmm), as they are: nothing pinned here.
