"""LeRobot plugin shim: importing it registers lcla's policy types (``lclaa``, ``pela``, ``lcbc``)."""

import models.policies  # noqa: F401  (registers the configs with lerobot's PreTrainedConfig)
import recorders.sim.lerobot_env  # noqa: F401,E402  (registers the env type lcla_nav for lerobot-eval)
