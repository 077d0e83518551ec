"""The prompt-conditioned policy (skill alignment transformer + chunk or diffusion head) and its trainer.

``config`` holds the hyper-parameters, ``model`` the network, ``data`` the training
windows, ``prompts`` where each mode's prompts come from, ``trainer`` the loop and
``runner`` inference (prompt sessions) and ``env_runner`` the loop that rolls a policy out in the kitchen.
"""
