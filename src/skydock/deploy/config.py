"""Config section ``deploy``: the companion node, the carrier-child link and the SITL bridge."""

from __future__ import annotations

from dataclasses import dataclass

from skydock.config_base import section
from skydock.deploy.companion_config import CompanionConfig
from skydock.deploy.link_config import LinkConfig
from skydock.deploy.sitl_config import SitlConfig


@dataclass(frozen=True)
class DeployConfig:
    """Deployment over MAVLink 2 (``deploy.*``)."""

    link: LinkConfig = section(LinkConfig)
    sitl: SitlConfig = section(SitlConfig)
    companion: CompanionConfig = section(CompanionConfig)


__all__ = ["DeployConfig"]
