"""Print the robot description, parameter, settings and interface tables (Markdown).

``tensegrity-describe TABLE`` prints one; ``--update FILE ...`` rewrites the generated
blocks of Markdown files and the generated config files (sim.yaml, campaign.yaml) whole.
The docs tables and the shipped config files are generated from the code's tables
(:mod:`.settings`), and tests check that they match. Tables of the other packages are
named ``module:function`` and imported when asked for.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from typing import Callable, Mapping

from .interfaces import INTERFACES
from .parameters import PROTOTYPE, UNCERTAIN, Parameter
from .robot import ACTUATOR_NAMES, NODE_NAMES, robot_description


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(header, rows) -> str:
    lines = [_row(header), _row(["---"] * len(header))]
    lines += [_row(r) for r in rows]
    return "\n".join(lines)


def faces_markdown() -> str:
    d = robot_description()
    node_rows = [(NODE_NAMES[i], ACTUATOR_NAMES[i // 2], "+" if i % 2 == 0 else "-",
                  *(f"{c * 1e3:.0f}" for c in d.nodes[i])) for i in range(len(d.nodes))]
    face_rows = []
    for f in d.faces:
        face_rows.append((f.name, f.kind, " ".join(NODE_NAMES[i] for i in f.nodes),
                          "-" if f.virtual_edge is None else
                          "-".join(NODE_NAMES[i] for i in f.virtual_edge),
                          " ".join(f"{c:+.3f}" for c in f.normal),
                          ", ".join(d.neighbours(f.name))))
    tendon_rows = [(f"T{k + 1}", NODE_NAMES[a], NODE_NAMES[b]) for k, (a, b) in enumerate(d.tendons)]
    return "\n\n".join([
        "### Nodes (reference state, mm)",
        _table(["node", "strut", "end", "x", "y", "z"], node_rows),
        "### Tendons (122.47 mm at the reference state)",
        _table(["tendon", "from", "to"], tendon_rows),
        "### Faces",
        _table(["face", "kind", "nodes", "virtual edge", "outward normal", "adjacent faces"],
               face_rows),
    ])


def _param_rows(params: Mapping[str, Parameter]):
    for p in params.values():
        yield (f"`{p.name}`", p.display_unit, f"{p.display():.6g}", p.range_text(), p.source)


def parameters_markdown() -> str:
    return "\n\n".join([
        "#### Uncertain parameters (robustness study)",
        _table(["name", "unit", "design value", "valid range", "source"], _param_rows(UNCERTAIN)),
        "#### Prototype parameters",
        _table(["name", "unit", "design value", "valid range", "source"], _param_rows(PROTOTYPE)),
    ])


def interfaces_markdown() -> str:
    rows = []
    for s in INTERFACES:
        qos = "-" if s.qos is None else f"{s.qos.reliability}, {s.qos.durability}, depth {s.qos.depth}"
        rows.append((f"`{s.name}`", s.kind, f"`{s.type}`", s.direction, qos, s.units,
                     "yes" if s.sim else "no", "yes" if s.hw else "no"))
    return _table(["name", "kind", "type", "direction", "QoS", "units", "sim", "hw"], rows)


def _lazy(ref: str) -> Callable[[], str]:
    """``"package.module:function"``, imported when called (the other packages' tables)."""
    def call() -> str:
        module, func = ref.split(":")
        return getattr(importlib.import_module(module), func)()
    call.__name__ = ref
    return call


TABLES: dict[str, Callable[[], str]] = {
    "faces": faces_markdown, "parameters": parameters_markdown,
    "interfaces": interfaces_markdown,
    "sim_settings": _lazy("tensegrity_sim.config:settings_markdown"),
    "physics_engines": _lazy("tensegrity_sim.registry:engines_table"),
    "hw_parameters": _lazy("tensegrity_hw.hw_node:settings_markdown"),
    "campaign_settings": _lazy("tensegrity_eval.campaigns.config:settings_markdown"),
    "eval_parameters": _lazy("tensegrity_eval.nodes.eval_node:settings_markdown"),
    "analyses": _lazy("tensegrity_eval.campaigns.analyses:analyses_markdown"),
    "campaign_executors": _lazy("tensegrity_eval.runtime.executors:executors_markdown"),
    "objectives": _lazy("tensegrity_eval.planning.planner:objectives_markdown"),
    "navigator_parameters": _lazy("tensegrity_eval.nodes.navigator_node:settings_markdown"),
}

#: Config files generated whole (file name -> its text).
FILES: dict[str, Callable[[], str]] = {
    "sim.yaml": _lazy("tensegrity_sim.config:sim_yaml"),
    "campaign.yaml": _lazy("tensegrity_eval.campaigns.config:campaign_yaml"),
}

_BEGIN = "<!-- BEGIN GENERATED {} (tensegrity-describe --update) -->"
_END = "<!-- END GENERATED {} -->"


def generated_blocks(text: str) -> dict[str, str]:
    """The generated blocks found in ``text``: table name -> its current content."""
    out = {}
    for name in TABLES:
        b, e = _BEGIN.format(name), _END.format(name)
        if b in text and e in text:
            out[name] = text.split(b, 1)[1].split(e, 1)[0].strip("\n")
    return out


def update_text(text: str) -> str:
    """``text`` with every generated block rewritten from the code."""
    for name in generated_blocks(text):
        b, e = _BEGIN.format(name), _END.format(name)
        head, rest = text.split(b, 1)
        _, tail = rest.split(e, 1)
        text = f"{head}{b}\n{TABLES[name]()}\n{e}{tail}"
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tensegrity-describe", description=__doc__)
    ap.add_argument("table", choices=sorted(TABLES), nargs="?", default="faces")
    ap.add_argument("--update", nargs="+", metavar="FILE",
                    help="rewrite the generated blocks of these Markdown files in place")
    args = ap.parse_args(argv)
    if args.update:
        for path in args.update:
            name = Path(path).name
            if name in FILES:
                Path(path).write_text(FILES[name](), encoding="utf-8")
                continue
            with open(path, encoding="utf-8") as fh:
                text = fh.read()
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(update_text(text))
        return 0
    sys.stdout.write(TABLES[args.table]() + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
