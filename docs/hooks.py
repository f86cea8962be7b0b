"""MkDocs hook: the run-schema tables of docs/schema.md, generated from curiosity/schema.py.

Each `<!-- schema:tags -->`, `<!-- schema:params -->`, `<!-- schema:metrics -->` or
`<!-- schema:artifacts -->` in a page becomes a table of that section of schema.py: every
constant's value, and its comment as the meaning (a constant without one shares the row of the
one above it). So the table cannot drift from the names the trainer writes and the analysis reads."""

from __future__ import annotations

import ast
import re
from pathlib import Path

SCHEMA = Path(__file__).resolve().parent.parent / "curiosity" / "schema.py"
SECTIONS = ("tags", "params", "metrics", "artifacts")


def rows(section: str) -> list[tuple[list[str], str]]:
    """([MLflow keys], meaning) of one section of schema.py, in its order."""
    source = SCHEMA.read_text()
    lines = source.splitlines()
    headings = {i + 1: m.group(1) for i, line in enumerate(lines) if (m := re.match(r"# -- (\w+)", line))}
    out: list[tuple[list[str], str]] = []
    for node in ast.parse(source).body:
        current = max((n for n in headings if n < node.lineno), default=0)
        if headings.get(current) != section or not isinstance(node, ast.Assign):
            continue
        name, value = node.targets[0], node.value
        if not (isinstance(name, ast.Name) and isinstance(value, ast.Constant) and isinstance(value.value, str)):
            continue  # an alias (NAME = OTHER_NAME), a tuple, a dict
        if section == "tags" and not name.id.endswith("_TAG"):
            continue
        if value.value.endswith("{}"):
            continue  # a pattern, not a name
        key = f"env/{value.value}" if section == "metrics" and "/" not in value.value else value.value
        comment = lines[node.end_lineno - 1].partition("  # ")[2].strip()
        if comment or not out:
            out.append(([key], comment))
        else:
            out[-1][0].append(key)
    return out


def table(section: str) -> str:
    body = []
    for keys, meaning in rows(section):
        cell = meaning.replace("|", "\\|")  # a pipe would end the cell
        body.append(f"| {', '.join(f'`{k}`' for k in keys)} | {cell} |")
    return "\n".join(["| name | meaning |", "|---|---|", *body])


def on_page_markdown(markdown: str, **kwargs) -> str:
    for section in SECTIONS:
        markdown = markdown.replace(f"<!-- schema:{section} -->", table(section))
    return markdown
