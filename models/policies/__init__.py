"""The three lcla policies as LeRobot policies (importing this registers ``lclaa``, ``pela``, ``lcbc``).

Each follows ``lerobot/policies/act``'s layout: ``configuration_<name>.py`` (the registered config),
``modeling_<name>.py`` (``<NAME>Policy``), ``processor_<name>.py`` (``make_<name>_pre_post_processors``).
``common/`` holds what they share: the frozen backbone/expert handling, the alignment loss, view folding.
"""

from models.policy_types import POLICY_TYPES

from .lcbc.configuration_lcbc import LCBCConfig
from .lclaa.configuration_lclaa import LCLAAConfig
from .pela.configuration_pela import PELAConfig

__all__ = ["POLICY_TYPES", "LCBCConfig", "LCLAAConfig", "PELAConfig"]
