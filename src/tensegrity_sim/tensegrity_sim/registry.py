"""The physics engines of the twin, one :class:`EngineSpec` each: the one home of what
differs between engines outside their own modules.

Config validation (:meth:`tensegrity_sim.config.SimConfig.validated`), the campaign's
sampling and config checks, the convergence study, every ``--physics`` flag, the sim
node's parameter descriptor and the docs tables read this registry; none of them names
an engine. A third engine is its own module (a subclass of
:class:`tensegrity_sim.engine.Physics`) and one entry in :data:`REGISTRY` -- or, from
another package, an entry point of :data:`ENTRY_POINT_GROUP` naming its spec.

An engine's class is named by a ``"module:Class"`` path and imported only when a twin is
built (:func:`tensegrity_sim.twin.make_twin`), the way an entry point is: an engine's
simulator (MuJoCo is an optional dependency) is not imported by who only checks a
config, and this module imports nothing of the package, so the engines, the config and
the factory import it without an import circle. A spec may also hold the class itself
(a test's fake engine).

This module has no ROS and no simulator imports.
"""
from __future__ import annotations

import importlib
import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from types import MappingProxyType
from typing import Any, Union


class EngineRegistryError(ValueError):
    """An engine name that is not registered, or a spec that cannot be registered."""


@dataclass(frozen=True)
class EngineSpec:
    """One physics engine of the twin.

    Attributes:
        name: the value of the ``physics`` setting that picks it (lower case, no spaces).
        title: its name in tables and messages ("PyBullet").
        factory: its :class:`~tensegrity_sim.engine.Physics` subclass, as the class or a
            ``"module:Class"`` path imported when a twin is built; the class is called as
            ``cls(config, **kwargs)`` with a validated SimConfig.
        time_step_setting: the SimConfig field that is this engine's largest physics step
            [s] (each engine's own, chosen by the convergence criterion).
        unsupported_settings: SimConfig fields this engine does not implement, each with
            the reason; a config that sets one away from its default is refused.
        unsupported_factors: model-form factors (tensegrity_eval.campaigns.sampling) it
            does not implement: a campaign on it may not draw them, and in a design that
            also draws the engine their fields are dropped on its trials.
        requirement: the pip requirement its module needs beyond the core ones (shown
            when the import fails), or "".
        summary: one line for the docs table.
    """

    name: str
    title: str
    factory: Union[str, type]
    time_step_setting: str
    unsupported_settings: Mapping[str, str] = field(default_factory=dict)
    unsupported_factors: frozenset[str] = frozenset()
    requirement: str = ""
    summary: str = ""

    def __post_init__(self) -> None:
        if not self.name or self.name != self.name.strip().lower() or " " in self.name:
            raise EngineRegistryError(f"an engine name is lower case without spaces, got "
                                      f"{self.name!r}")
        if isinstance(self.factory, str) and ":" not in self.factory:
            raise EngineRegistryError(f"engine {self.name!r}: factory {self.factory!r} is not "
                                      "a 'module:Class' path")
        object.__setattr__(self, "unsupported_settings",
                           MappingProxyType(dict(self.unsupported_settings)))
        object.__setattr__(self, "unsupported_factors", frozenset(self.unsupported_factors))

    def engine_class(self) -> type:
        """The engine's class (imported now if the spec names it by path); an engine whose
        module cannot be imported is an ImportError that says what to install."""
        if not isinstance(self.factory, str):
            return self.factory
        module, _, attr = self.factory.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except ImportError as e:
            hint = f": pip install '{self.requirement}' (pinned in requirements.txt)" \
                if self.requirement else ""
            raise ImportError(f"physics {self.name!r} needs {module} ({e}){hint}") from None


#: The registered engines by name, in the order flags and tables list them; the first is
#: the default (the design's).
REGISTRY: dict[str, EngineSpec] = {s.name: s for s in (
    EngineSpec("pybullet", "PyBullet", "tensegrity_sim.physics:TensegrityPhysics", "time_step",
               summary="the design's twin: Bullet rigid bodies, the cables explicit springs"),
    EngineSpec("mujoco", "MuJoCo", "tensegrity_sim.mujoco_physics:MuJoCoPhysics",
               "mujoco_time_step",
               unsupported_settings={"contact_stiffness": "MuJoCo has its own soft contact "
                                     "(solref), docs/simulation.md"},
               unsupported_factors=frozenset({"contact_stiffness"}),
               requirement="mujoco==4.1.0",
               summary="an independent second model of the same robot (docs/simulation.md)"),
)}


#: The entry-point group through which an installed package adds an engine: an entry
#: point ``name = "module:SPEC"`` whose object is an :class:`EngineSpec` of that name
#: (its module light: the engine's class is named by path and imported only when a
#: twin is built). Every process loads them when it first imports this module, so the
#: worker processes of a campaign know the same engines as its driver.
ENTRY_POINT_GROUP = "tensegrity_sim.engines"


def _load_entry_points() -> None:
    """Register the engines of :data:`ENTRY_POINT_GROUP`; a broken one is a warning that
    names it (the built-in engines stay usable), never a crash of every command."""
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            spec = ep.load()
            if not isinstance(spec, EngineSpec) or spec.name != ep.name:
                raise EngineRegistryError(f"{ep.value} is not an EngineSpec named {ep.name!r}")
            if spec.name not in REGISTRY:
                REGISTRY[spec.name] = spec
        except Exception as e:  # noqa: BLE001 - a third party's module may raise anything
            warnings.warn(f"physics engine entry point {ep.name} = {ep.value} "
                          f"({ENTRY_POINT_GROUP}) is not usable and was skipped: {e}",
                          RuntimeWarning, stacklevel=2)


_load_entry_points()


class _Names(Sequence[str]):
    """The registered engine names, live: a tuple-like view of :data:`REGISTRY` (what a
    setting's choices and a flag's choices hold, so a registered engine reaches them)."""

    def __getitem__(self, i):  # type: ignore[override]
        return tuple(REGISTRY)[i]

    def __len__(self) -> int:
        return len(REGISTRY)

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(REGISTRY))

    def __contains__(self, name: object) -> bool:
        return name in REGISTRY

    def __add__(self, other: Sequence[str]) -> tuple[str, ...]:
        return tuple(self) + tuple(other)

    def __eq__(self, other: object) -> bool:
        return tuple(self) == (tuple(other) if isinstance(other, (tuple, list, _Names)) else other)

    def __hash__(self) -> int:
        return hash(_Names)

    def __repr__(self) -> str:
        return repr(tuple(self))


#: The registered engine names (live view of :data:`REGISTRY`, default first).
ENGINE_NAMES: Sequence[str] = _Names()


def default_engine() -> str:
    """The default engine's name: the first registered (PyBullet, the design's)."""
    return next(iter(REGISTRY))


#: The default engine's name, as a constant for signatures and dataclass defaults.
DEFAULT_ENGINE: str = default_engine()
#: What ``--physics both`` runs and the cross-engine study compares: the first two
#: registered engines (PyBullet, the design's twin, and MuJoCo, the independent model).
COMPARED_ENGINES: tuple[str, str] = tuple(REGISTRY)[:2]  # type: ignore[assignment]
#: The engine of a log written before logs named theirs (``physics`` missing from a
#: trial's metadata): every trial then ran on PyBullet.
UNRECORDED_ENGINE: str = "pybullet"


def engine_spec(name: str) -> EngineSpec:
    """The spec of engine ``name``; an unknown name is an EngineRegistryError that lists
    the registered ones."""
    try:
        return REGISTRY[name]
    except (KeyError, TypeError):
        raise EngineRegistryError(f"physics must be one of {', '.join(REGISTRY)}, got "
                                  f"{name!r}") from None


def time_step_setting(name: str) -> str:
    """The SimConfig field of engine ``name``'s largest physics step."""
    return engine_spec(name).time_step_setting


def time_step_overrides(name: str, dt: float) -> dict[str, Any]:
    """The SimConfig values that set engine ``name``'s largest physics step to ``dt`` [s]."""
    return {time_step_setting(name): dt}


def without_unsupported(name: str, values: Mapping[str, Any], fields_of: Mapping[str, Sequence[str]]
                        ) -> dict[str, Any]:
    """``values`` (SimConfig values) without the fields of the model-form factors engine
    ``name`` does not implement (``fields_of``: factor name -> its fields)."""
    drop = {f for factor in engine_spec(name).unsupported_factors for f in fields_of.get(factor, ())}
    return {k: v for k, v in values.items() if k not in drop}


def register(spec: EngineSpec) -> None:
    """Add ``spec`` (its name must be new)."""
    if spec.name in REGISTRY:
        raise EngineRegistryError(f"engine {spec.name!r} is registered already")
    REGISTRY[spec.name] = spec


def unregister(name: str) -> None:
    """Remove engine ``name``; the default engine stays."""
    if name == DEFAULT_ENGINE:
        raise EngineRegistryError(f"the default engine {name!r} cannot be removed")
    engine_spec(name)
    del REGISTRY[name]


@contextmanager
def registered(spec: EngineSpec) -> Iterator[EngineSpec]:
    """``spec`` registered for the ``with`` block, removed after it."""
    register(spec)
    try:
        yield spec
    finally:
        unregister(spec.name)


def engines_table() -> str:
    """The docs table of the registered engines (markdown)."""
    rows = ["| physics | engine | its time step | does not implement | needs |",
            "|---|---|---|---|---|"]
    for s in REGISTRY.values():
        missing = ", ".join(f"{k} ({v})" for k, v in s.unsupported_settings.items()) or "-"
        rows.append(f"| `{s.name}` | {s.title}: {s.summary} | `{s.time_step_setting}` | "
                    f"{missing} | {('`' + s.requirement + '`') if s.requirement else 'core'} |")
    return "\n".join(rows)
