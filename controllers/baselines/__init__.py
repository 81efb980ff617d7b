"""MARL baselines in torch: IPPO and MAPPO (:mod:`controllers.baselines.ppo`, one file).

Not imported here, so that ``import controllers`` never pays for torch.
"""

# Where a run folder keeps its training state (``--resume``), beside the policy checkpoints
# (here, not in ppo, for the readers of run folders that do not import torch).
TRAIN_STATE_FILE = "checkpoints/train_state.pt"
