"""MARL baselines in torch: IPPO and MAPPO (:mod:`controllers.baselines.ppo`, one file).

Not imported here, so that ``import controllers`` never pays for torch.
"""
