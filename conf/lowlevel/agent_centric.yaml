# Any expert fitted and queried in each track's agent-centric frame
# (topotorch.lowlevel.agent_centric): the origin at the track's anchor-th point (the last
# observed one of the protocol), x along the heading there unless validation prefers the
# world's axes. The homotopy classes stay the world frame's. The expert inside is the GMM
# default; another: lowlevel@lowlevel.expert=per_class.
_target_: topotorch.lowlevel.agent_centric.AgentCentric
defaults:
  - agent_centric_schema
  - gmm@expert
  - _self_
anchor: ${oc.select:dataset.obs_len,8}   # the frame is read from the first anchor points
frame: auto                              # heading | world | auto: chosen on validation (heading first)
