"""Built-in scenes. Importing this package registers them; ``base.REGISTRY`` maps names to specs."""

from . import multiphase, slamming, tanks  # noqa: F401  (registers the scenes)
from .base import REGISTRY, SceneSetup, SceneSpec, get

__all__ = ["REGISTRY", "SceneSetup", "SceneSpec", "get"]
