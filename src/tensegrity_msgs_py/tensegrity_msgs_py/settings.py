"""One typed home for every setting: name, default, unit, valid range, doc.

A :class:`Setting` describes one value a user can set -- a physical parameter of the
prototype or of the twin (:mod:`.parameters`, ``tensegrity_sim.config``), a node's ROS
parameter (sim_node, hw_node, eval_node) or a field of a campaign config
(``tensegrity_eval.campaigns.campaign``). Everything else is derived from it, never retyped:

* validation -- :meth:`Setting.check` (the one validation engine: type, finiteness,
  open/closed range, choices; an integer is a number where a float is expected);
* the ROS ``ParameterDescriptor`` -- :meth:`Setting.descriptor` (description with unit,
  ``floating_point_range`` / ``integer_range``, ``read_only``);
* command-line flags -- :meth:`Setting.add_argument`;
* the shipped YAML files and the docs tables -- :meth:`Settings.yaml`,
  :meth:`Settings.markdown` (tests compare the shipped files with what they generate).

Values are SI; ``display_unit``/``display_factor`` give the unit shown to users (mm, g,
deg) where it differs.
"""
from __future__ import annotations

import argparse
import math
import re
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import yaml


class SettingError(ValueError):
    """A value of the wrong type or outside its setting's range; the text says which
    setting, the value and what is valid."""


def _fmt(x: float) -> str:
    if x == math.inf:
        return "inf"
    if x == -math.inf:
        return "-inf"
    return f"{x:.6g}"


#: A number YAML 1.1 leaves as text: an exponent without a dot or without a sign
#: (``1e20``, ``1.0e20``); ``nan``/``inf`` are not, and get no such hint.
_YAML11_EXPONENT = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)[eE][+-]?\d+$")


@dataclass(frozen=True)
class Setting:
    """One setting.

    Attributes:
        name: identifier: ROS parameter name, config key, ``--flag`` (``_`` -> ``-``).
        default: default / design value (SI); its type is the setting's type unless
            ``value_type`` is given (e.g. a setting whose default is ``None``).
        doc: what it is (one sentence; the unit is added where shown).
        unit: SI unit of ``default``, ``low`` and ``high`` ("" = dimensionless / text).
        low, high: valid range (inclusive unless ``low_open`` / ``high_open``).
        choices: the valid values of a text setting.
        read_only: read at start only (ROS ``read_only``; a run-time change is refused).
        display_unit, display_factor: the unit shown to users and SI -> display factor.
        source: where the value comes from (paper passage, a measurement, a choice).
        value_type: the value type when ``default`` does not say it.
        validator: extra check of a structured value (lists, mappings): returns the
            value or raises SettingError.
    """

    name: str
    default: Any
    doc: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: Sequence[Any] = ()
    read_only: bool = False
    display_unit: str | None = None
    display_factor: float = 1.0
    source: str = ""
    value_type: type | None = None
    validator: Callable[[Any], Any] | None = None

    # ---- what it is ----------------------------------------------------------------------
    @property
    def kind(self) -> type:
        return self.value_type if self.value_type is not None else type(self.default)

    @property
    def value(self) -> Any:
        """The default: for a physical parameter, its design / nominal value."""
        return self.default

    @property
    def shown_unit(self) -> str:
        """The unit users see ("" for a pure number: SI's "1" is not shown)."""
        u = self.unit if self.display_unit is None else self.display_unit
        return "" if u == "1" else u

    @property
    def bounds(self) -> tuple[float, float]:
        """(low, high), -inf / inf where a side is unbounded."""
        return (-math.inf if self.low is None else self.low,
                math.inf if self.high is None else self.high)

    def display(self, value: float | None = None) -> float:
        """``value`` (default: the default) in the display unit."""
        return (self.default if value is None else value) * self.display_factor

    def range_text(self, si: bool = False) -> str:
        """The valid values as users read them (in the display unit unless ``si``):
        ``[5, 100] Hz``, ``(0, 100000] N/m``, ``one of body, lumped``; "" when anything
        goes."""
        if self.choices:
            return "one of " + ", ".join(map(str, self.choices))
        if self.low is None and self.high is None:
            return ""
        f = 1.0 if si else self.display_factor
        lo = -math.inf if self.low is None else self.low * f
        hi = math.inf if self.high is None else self.high * f
        unit = self.unit if si else self.shown_unit
        u = f" {unit}" if unit and unit != "1" else ""
        if self.kind is int:
            lo_t, hi_t = (_fmt(x) if math.isinf(x) else str(int(x)) for x in (lo, hi))
            return f"[{lo_t}, {hi_t}]{u}"
        return (f"{'(' if self.low_open else '['}{_fmt(lo)}, {_fmt(hi)}"
                f"{')' if self.high_open else ']'}{u}")

    def range_text_both(self) -> str:
        """:meth:`range_text`, followed by the SI range where the display unit differs
        (``[0, 30] deg = [0, 0.523599] rad``): a ROS parameter is set in SI, so a
        refusal names the range in the unit the value was given in too."""
        rng = self.range_text()
        if not rng or self.choices or not self._displays_otherwise():
            return rng
        return f"{rng} = {self.range_text(si=True)}"

    def _displays_otherwise(self) -> bool:
        return self.display_factor != 1.0 or (self.display_unit not in (None, self.unit))

    # ---- validation ----------------------------------------------------------------------
    def _number_text(self, v: float) -> str:
        u = self.shown_unit
        shown = f"{_fmt(v * self.display_factor)}" + (f" {u}" if u else "")
        if self._displays_otherwise():
            shown += f" ({_fmt(v)} {self.unit})"
        return shown

    def check(self, value: Any) -> Any:
        """``value`` as this setting's type (an int for a float becomes that float), or
        SettingError naming the setting, the value and the valid range."""
        kind = self.kind
        rng = self.range_text_both()
        valid = f" (valid: {rng})" if rng else ""
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                if isinstance(value, str) and _YAML11_EXPONENT.match(value.strip()):
                    # YAML 1.1 (ROS parameter files, ros2 param set) reads 1e20 as text
                    raise SettingError(f"{self.name}: {value!r} is text, not a number "
                                       f"(in YAML 1.1 write 1.0e+20, not 1e20){valid}")
                raise SettingError(f"{self.name}: {value!r} is not a number{valid}")
            value = float(value)
        elif kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise SettingError(f"{self.name}: {value!r} is not an integer{valid}")
        elif kind is bool:
            if not isinstance(value, bool):
                raise SettingError(f"{self.name}: {value!r} is not true or false")
        elif kind is not object and not isinstance(value, kind):
            raise SettingError(f"{self.name}: {value!r} is not a {kind.__name__}{valid}")
        if kind in (int, float):
            if not math.isfinite(value):
                raise SettingError(f"{self.name}: {value!r} is not finite{valid}")
            below = self.low is not None and (value < self.low or (self.low_open and value == self.low))
            above = self.high is not None and (value > self.high
                                               or (self.high_open and value == self.high))
            if below or above:
                raise SettingError(f"{self.name} = {self._number_text(value)} is outside the "
                                   f"valid range {rng}")
        if self.choices and value not in self.choices:
            raise SettingError(f"{self.name} = {value!r}: use {rng}")
        if self.validator is not None:
            value = self.validator(value)
        return value

    def validate(self, value: Any) -> float:
        """A physical parameter's value as a float (:meth:`check`)."""
        return float(self.check(value))

    # ---- ROS -------------------------------------------------------------------------------
    def ros_description(self) -> str:
        """The descriptor's description: the meaning, the unit, whether start-only."""
        text = self.doc + (f" [{self.unit}]" if self.unit else "")
        if self._displays_otherwise() and self.range_text():
            text += f" (valid {self.range_text_both()})"
        return text + (" (read at start only)" if self.read_only else "")

    def descriptor(self):
        """The rclpy ``ParameterDescriptor``: description with unit, the range (a
        continuous ``floating_point_range``, step 0, or an ``integer_range``, step 1)
        where both bounds are finite (ROS ranges are closed and finite: an open bound
        is left to :meth:`check`, which the node runs first), the choices as additional
        constraints, ``read_only`` for a start-only setting."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

        d = ParameterDescriptor(description=self.ros_description(), read_only=self.read_only)
        if self.choices:
            d.additional_constraints = "one of " + ", ".join(map(str, self.choices))
        finite = (self.low is not None and self.high is not None
                  and math.isfinite(self.low) and math.isfinite(self.high))
        if finite and self.kind is int:
            d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high),
                                            step=1)]
        elif finite and self.kind is float:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(self.low), to_value=float(self.high), step=0.0)]
        return d

    # ---- command line ----------------------------------------------------------------------
    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def help_text(self, default: Any = None) -> str:
        """``doc [range] (default: x)`` for ``--help``."""
        rng = self.range_text()
        d = self.default if default is None else default
        shown = (f"{_fmt(d * self.display_factor)} {self.shown_unit}".strip()
                 if isinstance(d, float) else d)
        return self.doc + f" ({'valid ' + rng + '; ' if rng else ''}default: {shown})"

    def add_argument(self, parser, default: Any = None, **kw: Any) -> None:
        """Add ``--name`` to an argparse parser; its value is checked by :meth:`check`
        (parse errors name the flag) and it stays None when not given, so a config
        file's value is kept."""
        def parse(text: str) -> Any:
            try:
                v: Any = text
                if self.kind in (int, float):
                    v = int(text) if self.kind is int else float(text)
                return self.check(v)
            except (SettingError, ValueError) as e:
                raise argparse.ArgumentTypeError(str(e)) from None

        parser.add_argument(self.flag, dest=kw.pop("dest", self.name), type=parse, default=None,
                            help=kw.pop("help", self.help_text(default)),
                            metavar=kw.pop("metavar", self._metavar()), **kw)

    def _metavar(self) -> str:
        if self.choices:
            return "{" + ",".join(map(str, self.choices)) + "}"
        return {int: "N", float: "X"}.get(self.kind, self.name.upper())

    # ---- files -----------------------------------------------------------------------------
    def yaml_value(self, value: Any = None) -> str:
        v = self.default if value is None else value
        return yaml.safe_dump(v, default_flow_style=True, width=1000).strip().removesuffix("...").strip()


class Settings(Mapping[str, Setting]):
    """An ordered table of settings, by name."""

    def __init__(self, settings: Iterable[Setting]):
        self._s: dict[str, Setting] = {}
        for s in settings:
            if s.name in self._s:
                raise ValueError(f"setting {s.name!r} defined twice")
            self._s[s.name] = s

    def __getitem__(self, name: str) -> Setting:
        return self._s[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._s)

    def __len__(self) -> int:
        return len(self._s)

    def __add__(self, other: "Settings | Iterable[Setting]") -> "Settings":
        return Settings([*self.values(), *(other.values() if isinstance(other, Settings) else other)])

    def defaults(self) -> dict[str, Any]:
        return {k: s.default for k, s in self._s.items()}

    def check(self, values: Mapping[str, Any], what: str = "setting") -> dict[str, Any]:
        """Every value checked; an unknown name raises SettingError with the known ones."""
        unknown = sorted(set(values) - set(self._s))
        if unknown:
            raise SettingError(f"unknown {what}(s) {', '.join(unknown)}; known: "
                               f"{', '.join(sorted(self._s))}")
        return {k: self._s[k].check(v) for k, v in values.items()}

    def yaml(self, header: str = "", indent: int = 0, values: Mapping[str, Any] | None = None,
             names: Iterable[str] | None = None) -> str:
        """``name: default  # [range] unit -- doc`` lines, ``header`` (comment lines) first."""
        pad = " " * indent
        rows = []
        for name in (names if names is not None else self._s):
            s = self._s[name]
            v = s.yaml_value(None if values is None else values.get(name))
            note = s.range_text(si=True) or (s.unit if s.unit not in ("", "1") else "")
            if s.choices and len(s.choices) > 4:
                note = ""
            short = re.split(r"; |\.\s+(?=[A-Z])", s.doc)[0]
            rows.append((f"{pad}{name}: {v}", f"# {short}" + (f"; {note}" if note else "")))
        width = max(len(a) for a, _ in rows) + 2
        body = "\n".join(f"{a:<{width}}{b}".rstrip() for a, b in rows)
        return (header.rstrip() + "\n" if header else "") + body + "\n"

    def markdown(self, names: Iterable[str] | None = None, source: bool = False) -> str:
        """A Markdown table: name, default (display unit), valid range, meaning."""
        head = "| name | default | valid | meaning |" + (" source |" if source else "")
        rule = "|---|---|---|---|" + ("---|" if source else "")
        lines = [head, rule]
        for name in (names if names is not None else self._s):
            s = self._s[name]
            d = s.default
            shown = (f"{_fmt(d * s.display_factor)} {s.shown_unit}".strip()
                     if isinstance(d, float) else f"`{s.yaml_value()}`")
            extra = " (read at start only)" if s.read_only else ""
            lines.append(f"| `{name}` | {shown} | {s.range_text() or '-'} | {s.doc}{extra} |"
                         + (f" {s.source} |" if source else ""))
        return "\n".join(lines)
