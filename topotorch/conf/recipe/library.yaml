# @package _global_
# The library's defaults (conf/lowlevel/gmm.yaml), as they are: nothing pinned here.
