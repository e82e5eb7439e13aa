# @package _global_
# Paper scale, the baseline rows of paper Tables 1 and 2 (tab:robotcar, tab:4seasons): each network
# of conf/model that the paper compares with, on each scene of those tables. The cells pair a
# network with its window size, so they are not one product of values: the reproduce script
# launches them (a sweep per window size), e.g.
#   robustloc-train -m --config-dir experiments +sweep=paper/baselines model=geoposenet,atloc data.n_frames=1 data=...
# (python -m robustloc.paper.reproduce runs every sweep, only the missing cells.)
defaults:
  - /scale: paper
