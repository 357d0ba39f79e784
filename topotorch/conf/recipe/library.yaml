# @package _global_
# The library's defaults (conf/train.yaml's lowlevel, auto), as they are: nothing pinned here.
