"""Write the documentation's generated reference pages from the code's declarations.

    python tools/gen_docs.py           # write docs/reference/*.md
    python tools/gen_docs.py --check   # exit 1 naming each page that differs

- ``docs/reference/scenario.md``: every scenario key (:data:`eely_model.schema.SCENARIO_KEYS`,
  which ``tests/eely_model/test_schema.py`` holds against the validators).
- ``docs/reference/nodes.md``: each node's executable, name and declared parameters
  (``PARAMS``: default, constraints, range, whether ``ros2 param set`` takes effect), and
  every topic with its type, offered QoS and content (:mod:`eely_msgs_py.topics`).
- ``docs/reference/cli.md``: the ``eely`` command's help, command by command.

``tests/test_docs.py`` runs the check, so a page that no longer says what the code declares
fails the test command.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
PAGES = ("scenario", "nodes", "cli")
sys.path.insert(0, str(ROOT))   # document this tree, whatever is installed
HEADER = "<!-- Written by tools/gen_docs.py from the code's declarations: do not edit. -->\n\n"


def _md(text: str) -> str:
    """The roles and literals of a reStructuredText docstring as Markdown code."""
    text = re.sub(r":\w+:`~?([\w.]+)`", lambda m: f"`{m.group(1).rsplit('.', 1)[-1]}`", text)
    return text.replace("``", "`")


def _cell(text: str) -> str:
    return _md(text).replace("|", "\\|").replace("\n", " ")


def scenario_page() -> str:
    """The scenario keys' reference, grouped by top-level section."""
    from eely_model.schema import SCENARIO_KEYS

    out = [HEADER, "# Scenario keys\n\n",
           "Every key of a scenario file, in file units. `tasks[]` stands for any task, "
           "`<channel>` for a sensor channel, `<quantity>` for an uncertainty or current "
           "quantity. A range applies to every element of a list; `--set KEY=VALUE` takes the "
           "dotted path with list items by index (`tasks.1.setpoints`). A value outside its "
           "range, an unknown key or a missing one is refused naming the field. See "
           "[Running scenarios](../scenarios.md) and [The imperfect world]"
           "(../concepts/world.md) for what they do.\n"]
    section = None
    for key in SCENARIO_KEYS:
        top = key.path.split(".")[0].replace("[]", "")
        top = top if "." in key.path or key.kind == "mapping" else "top level"
        if top.startswith("<"):
            top = "world"
        if top != section:
            section = top
            title = "Top level" if top == "top level" else f"`{top}`"
            out.append(f"\n## {title}\n\n| key | type | unit | range | default | meaning |\n"
                       "|---|---|---|---|---|---|\n")
        out.append(f"| `{key.path}` | {key.kind} | {_cell(key.unit)} | "
                   f"{_cell(key.range_text())} | {_cell(key.default)} | {_cell(key.text)} |\n")
    return "".join(out)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f"`{v!r}`" if v else "`''`"
    return f"`{v}`"


def nodes_page() -> str:
    """Each node's executable and parameters, then the topics."""
    from eely_bringup.launcher import NODE_EXECUTABLES
    from eely_bringup.nodes_entry import NODES
    from eely_msgs_py import topics
    from eely_msgs_py.ros import BASE_PARAMS

    out = [HEADER, "# Nodes, topics and parameters\n\n",
           "What each node declares, as `ros2 param describe` shows it: the default, the "
           "constraints a value must meet (checked at start and by `ros2 param set`), "
           "and whether the node reads it while running (*dynamic*; every other "
           "parameter is read-only once the node runs). See [The node suite](../nodes.md) for "
           "how they work together.\n\n## Nodes\n"]
    executables = dict(NODE_EXECUTABLES, viz=("eely_bringup", "viz_node"))
    for short, (module, cls_name) in NODES.items():
        cls = getattr(importlib.import_module(module), cls_name)
        package, exe = executables[short]
        doc = " ".join((cls.__doc__ or "").strip().split("\n\n")[0].split())
        out.append(f"\n### `{cls.NAME}`\n\n{_md(doc)}\n\n"
                   f"`ros2 run {package} {exe}` (module `{module}`, class `{cls_name}`)\n\n"
                   "| parameter | default | constraints | dynamic | description |\n"
                   "|---|---|---|---|---|\n")
        for name, spec in {**BASE_PARAMS, **cls.PARAMS}.items():
            text = getattr(spec.check, "constraints", "") or "-"
            out.append(f"| `{name}` | {_value(spec.default)} | {_cell(text)} | "
                       f"{'yes' if spec.dynamic else 'no'} | {_cell(spec.description)} |\n")
    out.append("\n## Topics\n\nEvery run topic is offered with the QoS below; the loop's nodes "
               f"subscribe {topics.LOOP_SUB_QOS.reliability.replace('_', ' ')}, the recorder "
               "reliable. Names are relative to the run's namespace.\n\n"
               "| topic | type | QoS (reliability, durability, depth) | content |\n"
               "|---|---|---|---|\n")
    missing = sorted(set(topics.TOPIC_TYPES) - set(topics.TOPIC_CONTENT))
    if missing:
        raise SystemExit(f"gen_docs: eely_msgs_py.topics.TOPIC_CONTENT lacks {', '.join(missing)}")
    latched = {topics.ROBOT_DESCRIPTION: topics.DESCRIPTION_QOS, topics.READY: topics.READY_QOS}
    for topic, content in topics.TOPIC_CONTENT.items():
        qos = topics.TOPIC_QOS.get(topic) or latched.get(topic, topics.CONTROL_QOS)
        kind = topics.TOPIC_TYPES.get(topic, content.split(":")[0])
        if topic not in topics.TOPIC_TYPES:
            content = content.split(": ", 1)[1]
        out.append(f"| `{topic}` | {kind} | {qos.reliability}, {qos.durability}, {qos.depth} "
                   f"| {_cell(content)} |\n")
    return "".join(out)


def cli_page() -> str:
    """``eely --help`` and each command's help."""
    from eely_bringup.cli import build_parser

    parser = build_parser()
    parser.prog = "eely"
    out = [HEADER, "# Command line\n\n", "```text\n", parser.format_help(), "```\n"]
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in subs.choices.items():
        out += [f"\n## `eely {name}`\n\n```text\n", sub.format_help(), "```\n"]
        nested = [a for a in sub._actions if isinstance(a, argparse._SubParsersAction)]
        for action in nested:
            for inner, p in action.choices.items():
                out += [f"\n### `eely {name} {inner}`\n\n```text\n", p.format_help(), "```\n"]
    return "".join(out)


def pages() -> dict[Path, str]:
    """Each generated page's path and text."""
    import os

    os.environ["COLUMNS"] = "100"   # argparse wraps the help to this width
    return {ROOT / "docs" / "reference" / "scenario.md": scenario_page(),
            ROOT / "docs" / "reference" / "nodes.md": nodes_page(),
            ROOT / "docs" / "reference" / "cli.md": cli_page()}


def main(argv: list[str] | None = None) -> int:
    """Write the pages, or with ``--check`` say which differ from what is written."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare instead of writing")
    args = ap.parse_args(argv)
    stale = []
    for path, text in pages().items():
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(path)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
    for path in stale:
        sys.stderr.write(f"{path.relative_to(ROOT)} differs from what tools/gen_docs.py "
                         "writes: run python tools/gen_docs.py\n")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
