"""The robot and its world. Importing this package registers `repro/ICubDevelop-v0` with gymnasium."""

import gymnasium

ENV_ID = "repro/ICubDevelop-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point="repro.envs.icub_env:ICubDevelopEnv")
