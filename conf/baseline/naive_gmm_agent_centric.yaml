# The naive GMM (baseline/naive_gmm) in each track's agent-centric frame, as
# lowlevel=agent_centric fits ours: beside lowlevel=agent_centric it is that expert's own
# twin (its shared fit, in the frame it chose).
_target_: topotorch.lowlevel.agent_centric.AgentCentric
defaults:
  - naive_gmm_agent_centric_schema
  - naive_gmm@expert
  - _self_
anchor: ${oc.select:dataset.obs_len,8}
frame: auto
