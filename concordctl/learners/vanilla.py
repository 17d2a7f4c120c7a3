"""Vanilla: the DOP core trained on the teammates one after another, nothing against forgetting."""

from __future__ import annotations

from dataclasses import dataclass

from concordctl.learners.config import CoreConfig
from concordctl.learners.core import Learner


@dataclass
class VanillaConfig(CoreConfig):
    """Vanilla reads the DOP core's settings only."""


class Vanilla(Learner):
    """DOP trained on the teammates one after another, nothing against forgetting."""

    algo = "vanilla"
    Config = VanillaConfig
