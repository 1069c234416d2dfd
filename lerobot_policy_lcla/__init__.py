"""LeRobot plugin shim: importing it registers lcla's policy types (``lclaa``, ``pela``, ``lcbc``)."""

import models.policies  # noqa: F401  (registers the configs with lerobot's PreTrainedConfig)
