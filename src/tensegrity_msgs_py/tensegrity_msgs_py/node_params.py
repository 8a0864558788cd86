"""Command-line and parameter handling shared by the nodes (sim_node, hw_node).

* ``--help``/``-h`` (before ``--ros-args``) prints the parameters with units and ranges
  and exits 0 before rclpy is initialised: nothing joins any DDS domain;
* an integer given for a float parameter (``-p tendon_stiffness:=200``) is taken as the
  number it is, instead of rclpy's InvalidParameterTypeException traceback;
* an override that names no declared parameter (``-p bogus:=1``) is warned about with
  the valid names;
* every parameter is a :class:`~.settings.Setting`, declared with its
  ``ParameterDescriptor`` (:meth:`~.settings.Setting.descriptor`):
  description with its unit, its range as ``floating_point_range`` / ``integer_range``
  (so ``ros2 param describe`` shows it and rclpy enforces it), ``read_only`` for what
  is read at start only;
* :class:`ParameterGate` (a Node mixin) takes an integer for a float parameter at run
  time too (``ros2 param set /sim_node slope 0``) and lets the node's own check answer
  first, so a refusal names the parameter, the value and the range in the node's words.
"""
from __future__ import annotations

from typing import Any, Callable, Iterable, Sequence

from .settings import Setting

HELP_FLAGS = ("-h", "--help")
#: Overrides rclpy or the middleware understand without a declaration.
_BUILTIN = ("use_sim_time", "start_type_description_service")


def wants_help(argv: Sequence[str] | None) -> bool:
    args = list(argv or [])[1:]
    if "--ros-args" in args:
        args = args[:args.index("--ros-args")]
    return any(a in HELP_FLAGS for a in args)


def usage(prog: str, summary: str, params: Iterable[Setting]) -> str:
    lines = [f"usage: ros2 run <package> {prog} [--ros-args -p NAME:=VALUE ...]", "",
             summary.strip(), "", "parameters (name, default, valid range / unit, meaning):"]
    for p in params:
        rng = p.range_text()
        extra = " (read at start only)" if p.read_only else ""
        lines.append(f"  {p.name} = {p.default!r}" + (f"  {rng}" if rng else "")
                     + f"\n      {p.doc}{extra}")
    lines += ["", "An integer is accepted for a float parameter; an unknown name is warned about."]
    return "\n".join(lines)


def _overrides(node) -> dict:
    return getattr(node, "_parameter_overrides", None) or {}


def accept_integers_for_floats(node, float_names: Iterable[str]) -> None:
    """Before declaring: turn ``-p name:=200`` into 200.0 for the float parameters."""
    from rclpy.parameter import Parameter

    ov = _overrides(node)
    for name in float_names:
        p = ov.get(name)
        if p is not None and p.type_ == Parameter.Type.INTEGER:
            ov[name] = Parameter(name, Parameter.Type.DOUBLE, float(p.value))


def override_values(node) -> dict[str, Any]:
    """The ``-p name:=value`` overrides given to ``node`` (name -> Python value)."""
    return {name: p.value for name, p in _overrides(node).items()}


def ints_as_floats(params: Sequence, float_names: Iterable[str]) -> list:
    """``params`` (rclpy Parameters) with an INTEGER for a float parameter made a DOUBLE."""
    from rclpy.parameter import Parameter

    names = set(float_names)
    return [Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            if p.name in names and p.type_ == Parameter.Type.INTEGER else p for p in params]


class ParameterGate:
    """Mixin for an rclpy ``Node`` subclass (list it before ``Node``): every run-time
    parameter change (the ``set_parameters`` and ``set_parameters_atomically`` services,
    ``ros2 param set``) passes here before rclpy's own descriptor checks.

    * an integer for a float parameter becomes that float (rclpy would refuse it as the
      wrong type);
    * ``parameter_check(params) -> reason | None``, if set, answers first: a refusal
      keeps the node's message (name, value, valid range, "read at start only");
      rclpy's descriptor checks (type, range, read_only) still hold behind it.
    """

    float_parameters: frozenset = frozenset()
    parameter_check: Callable[[list], str | None] | None = None

    def set_parameters_atomically(self, parameter_list):
        from rcl_interfaces.msg import SetParametersResult

        params = ints_as_floats(parameter_list, self.float_parameters)
        check = self.parameter_check
        reason = check(params) if check is not None else None
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        return super().set_parameters_atomically(params)

    def set_parameters(self, parameter_list):
        return [self.set_parameters_atomically([p]) for p in parameter_list]


def declare_parameters(node, params: Iterable[Setting], invalid: Callable[[str], Exception]
                       ) -> None:
    """Declare ``params`` on ``node`` with their descriptors; a start-up override rclpy
    refuses raises ``invalid(reason)`` (the node's own exception, naming the parameter)."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    for p in params:
        try:
            node.declare_parameter(p.name, p.default, p.descriptor())
        except InvalidParameterTypeException:
            raise invalid(f"{p.name} expects a {type(p.default).__name__}") from None
        except InvalidParameterValueException as e:
            raise invalid(str(e)) from None


def unknown_overrides(node, known: Iterable[str]) -> list[str]:
    known = set(known) | set(_BUILTIN)
    return sorted(n for n in _overrides(node)
                  if n not in known and not n.startswith("qos_overrides."))


def warn_unknown_overrides(node, known: Iterable[str]) -> list[str]:
    known = sorted(set(known))
    bad = unknown_overrides(node, known)
    if bad:
        node.get_logger().warning(f"unknown parameter(s) {', '.join(bad)} ignored; valid: "
                                  f"{', '.join(known)}")
    return bad
