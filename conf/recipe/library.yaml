# @package _global_
# The library's defaults (conf/train.yaml's lowlevel, adapted), as they are: nothing pinned here.
