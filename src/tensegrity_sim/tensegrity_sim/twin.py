"""The one factory of the twin: :func:`make_twin` builds the engine a config names.

The engine's class comes from its :class:`~tensegrity_sim.registry.EngineSpec` (imported
only now: an optional simulator is not needed to check a config), is checked to be a
:class:`~tensegrity_sim.engine.Physics` of that name, and is built with the validated
config.
"""
from __future__ import annotations

from typing import Any

from .config import SimConfig
from .engine import Physics, PhysicsError
from .registry import engine_spec


def make_twin(config: SimConfig | None = None, **kwargs: Any) -> Physics:
    """The twin of ``config`` on the engine it names (``config.physics``); ``kwargs`` go
    to the engine (``gui``, ``ground``). An engine whose simulator is missing is a
    PhysicsError that says what to install; an unknown engine, a SimConfigError."""
    config = (config or SimConfig()).validated()
    spec = engine_spec(config.physics)
    try:
        cls = spec.engine_class()
    except ImportError as e:
        raise PhysicsError(str(e)) from None
    if not (isinstance(cls, type) and issubclass(cls, Physics)) or cls.ENGINE != spec.name:
        raise PhysicsError(f"engine {spec.name!r}: {spec.factory!r} is not a Physics subclass "
                           f"whose ENGINE is {spec.name!r}")
    return cls(config, **kwargs)
