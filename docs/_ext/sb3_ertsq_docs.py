"""Directives that keep the site in step with the code, so a page cannot describe a parameter or a flag that is gone.

- ``{parameter-table} sb3_ertsq.ERTSQ``: one row per constructor parameter, in the signature's order: the paper's
  symbol (and where the paper defines it), the default, and the meaning from the class's ``:param:`` docstring.
  A parameter without a docstring entry is a warning, so the build (run with ``-W``) fails.
- ``{cli-help} train``: the ``--help`` text of an ``sb3-ertsq`` command (``{cli-help} experiment run``: of one
  of its actions), from the parser the command runs.
- ``{markdown-class} sb3_ertsq.envs.MazeEnv``: a class whose docstring is Markdown (gymnasium's layout for envs).

Docstrings elsewhere are reST (SB3's ``:param x:``) written for reading as text: ``|δ|`` means an absolute value,
not a reST substitution, so pipes outside tables are escaped before autodoc parses them.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
from typing import Any

from docutils import nodes
from docutils.parsers.rst import Directive
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.util import logging

logger = logging.getLogger(__name__)

# The paper's symbol for each parameter, and where the paper defines it. Parameters the paper has no symbol for
# (memory bounds, SB3's own arguments, our extensions) are left without one.
PAPER_SYMBOLS: dict[str, str] = {
    "learning_rate": "β (eq. 3)",
    "gamma": "γ (eq. 3)",
    "exploration_rate": "ε (ε-greedy, section 2)",
    "planning_steps": "N (Algorithm 1), T (Algorithm 4)",
    "sample_threshold": "N_th (split condition 1)",
    "state_variance_threshold": "σ²_sth (split condition 2, eq. 11)",
    "reward_variance_threshold": "σ²_rth (split condition 3)",
    "terminal_variance_threshold": "σ²_tth (condition 4, ours)",
    "exploration_weight": "λ (eq. 13)",
    "unvisited_count": "ν (eq. 13: C = 0, ours)",
    "delta_q": "ΔQ (eq. 13)",
    "delta_q_scale": "ΔQ (eq. 13)",
    "planning_counts": "C(l_i, a) (eq. 13)",
    "exploration_log": "log C (eq. 13)",
    "split_rule": "split value: AOM (eq. 7), MOR (eq. 19), USS (eq. 20)",
    "bins": "discrete(·) (section 3.1)",
    "bounds": "discrete(·) (section 3.1)",
    "buffer_size": "the experience table (ref. [18])",
    "replacement": "the table's replacement rule (ref. [18])",
    "state_memory": "I_R (Algorithm 2)",
    "priority_threshold": "θ (prioritized sweeping, Sutton & Barto 8.4)",
}


def _param_docs(cls: type) -> dict[str, str]:
    """``:param name: text`` entries of the class and its bases (a subclass's entry wins)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        text = inspect.getdoc(klass) or ""
        for match in re.finditer(r"^:param (\w+):(.*?)(?=^:\w|\Z)", text, flags=re.M | re.S):
            docs[match.group(1)] = " ".join(match.group(2).split())
    return docs


def _import(dotted: str) -> Any:
    module, _, name = dotted.rpartition(".")
    return getattr(importlib.import_module(module), name)


def _paragraph(text: str, state: Any, lineno: int) -> list[nodes.Node]:
    # The pages are MyST: the docstrings' reST roles (:class:`X`) become MyST's ({class}`X`).
    parsed, messages = state.inline_text(re.sub(r":(\w+):`", r"{\1}`", text), lineno)
    return [nodes.paragraph("", "", *parsed), *messages]


class ParameterTable(Directive):
    required_arguments = 1
    has_content = False

    def run(self) -> list[nodes.Node]:
        cls = _import(self.arguments[0])
        docs = _param_docs(cls)
        signature = inspect.signature(cls.__init__)
        rows = []
        for name, parameter in signature.parameters.items():
            if name == "self" or name.startswith("_"):
                continue
            if name not in docs:
                logger.warning(f"{self.arguments[0]}: parameter {name!r} has no :param: entry in the docstring")
                continue
            default = "—" if parameter.default is inspect.Parameter.empty else repr(parameter.default)
            rows.append((f"``{name}``", PAPER_SYMBOLS.get(name, ""), f"``{default}``", docs[name]))
        table = nodes.table(classes=["longtable"])
        group = nodes.tgroup(cols=4)
        table += group
        for width in (20, 18, 14, 48):
            group += nodes.colspec(colwidth=width)
        head = nodes.thead()
        group += head
        head += nodes.row(
            "", *(nodes.entry("", nodes.paragraph(text=t)) for t in ("parameter", "paper", "default", "meaning"))
        )
        body = nodes.tbody()
        group += body
        for row in rows:
            body += nodes.row("", *(nodes.entry("", *_paragraph(cell, self.state, self.lineno)) for cell in row))
        return [table]


class CliHelp(Directive):
    required_arguments = 1
    optional_arguments = 1  # the action of a command that has them: {cli-help} experiment run
    has_content = False

    def run(self) -> list[nodes.Node]:
        from sb3_ertsq.cli import build_parser

        os.environ["COLUMNS"] = "110"  # argparse wraps at the terminal's width: the page's is fixed
        parser = build_parser()
        commands = next(a for a in parser._actions if a.dest == "command")
        name = self.arguments[0]
        if name not in commands.choices:
            logger.warning(f"cli-help: no command {name!r} (commands: {', '.join(commands.choices)})")
            return []
        command = commands.choices[name]
        if len(self.arguments) > 1:
            actions = next(a for a in command._actions if a.dest == "action")
            if self.arguments[1] not in actions.choices:
                logger.warning(f"cli-help: {name} has no action {self.arguments[1]!r}")
                return []
            command = actions.choices[self.arguments[1]]
        text = command.format_help()
        block = nodes.literal_block(text, text)
        block["language"] = "text"
        return [block]


class MarkdownClass(Directive):
    required_arguments = 1
    has_content = False

    def run(self) -> list[nodes.Node]:
        cls = _import(self.arguments[0])
        signature = str(inspect.signature(cls.__init__)).replace("(self, ", "(").replace("(self)", "()")
        signature = re.sub(r" -> .*$", "", signature)
        # Section headings inside a class entry would break the page's structure: they become bold lines.
        text = re.sub(r"^#+ (.*)$", r"**\1**", inspect.getdoc(cls) or "", flags=re.M)
        container = nodes.container()
        block = [f"````{{py:class}} {self.arguments[0]}{signature}", *text.splitlines(), "````"]
        self.state.nested_parse(StringList(block, source=self.arguments[0]), 0, container)
        return container.children


def escape_pipes(app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    for k, line in enumerate(lines):
        if not line.lstrip().startswith(("|", "+-")):
            lines[k] = line.replace("|", "\\|")


def skip_class_attributes(app: Sphinx, what: str, name: str, obj: Any, skip: bool, options: Any) -> bool | None:
    # An algorithm's ``kernel_arrays`` and the like name the classes its compiled step is built from: internals.
    if what == "class" and inspect.isclass(obj):
        return True
    return None


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_directive("parameter-table", ParameterTable)
    app.add_directive("cli-help", CliHelp)
    app.add_directive("markdown-class", MarkdownClass)
    app.connect("autodoc-process-docstring", escape_pipes)
    app.connect("autodoc-skip-member", skip_class_attributes)
    return {"parallel_read_safe": True, "version": "1"}
