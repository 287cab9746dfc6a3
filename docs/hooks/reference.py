"""MkDocs hook: the reference pages generated at build time from the code, and every
reference in the pages checked against it (in strict mode a stale one fails the build).

- reference/cli.md from the argparse parsers of `backend.cli`;
- reference/api.md and reference/openapi.json from the app's OpenAPI;
- reference/rest.md: backend/app/API.md, the REST and websocket contract;
- a `flexlab COMMAND … --flag` or a `GET /api/…` route named in a page that the parsers or
  the OpenAPI do not have is a warning."""

from __future__ import annotations

import argparse
import json
import logging
import re
from pathlib import Path
from typing import Any

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[2]
API_MD = ROOT / "backend" / "app" / "API.md"
log = logging.getLogger("mkdocs.plugins.flexlab")
COMMAND = re.compile(r"(?:`|bin/)flexlab ([a-z]+)([^`\n]*)")
"""A command as the pages write it: in code, `flexlab …` or `.venv/bin/flexlab …`."""
FLAG = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]*)")
ROUTE = re.compile(r"\b(GET|POST|PUT|PATCH|DELETE) (/(?:api|ws)/[A-Za-z0-9_{}/:.-]*)")


def subcommands() -> dict[str, argparse.ArgumentParser]:
    """Every command's parser by its name (`design pd` for a command's own subcommands)."""
    from backend.cli import parser

    def nested(prefix: str, p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
        sub = next((a for a in p._actions if isinstance(a, argparse._SubParsersAction)), None)
        if sub is None:
            return {prefix: p}
        return {k: v for n, c in sub.choices.items() for k, v in nested(f"{prefix} {n}", c).items()}

    return {k.strip(): v for k, v in nested("", parser()).items()}


def openapi() -> dict[str, Any]:
    from backend.app.main import create_app
    from backend.app.settings import Settings

    return create_app(Settings(database_url="sqlite://")).openapi()


def option_row(action: argparse.Action) -> str:
    names = ", ".join(f"`{n}`" for n in action.option_strings) or f"`{action.dest}`"
    if action.choices and not isinstance(action, argparse._SubParsersAction):
        names += "<br>" + " \\| ".join(f"`{c}`" for c in action.choices)
    default = action.default
    shown = "" if default in (None, False, argparse.SUPPRESS) or action.nargs == 0 else default
    text = (action.help or "").replace("|", "\\|").replace("\n", " ")
    if "%(default)" in text:
        text = text.replace("%(default)s", str(default)).replace("%(default)r", repr(default))
    return f"| {names} | {text} | {f'`{shown}`' if shown != '' else ''} |"


def cli_page(commands: dict[str, argparse.ArgumentParser]) -> str:
    lines = [
        "# Command line",
        "",
        "Generated from the parsers of `flexlab` (`backend/cli`) when the documentation is",
        "built. Every command takes `--help`; a bad value ends in one line naming the flag",
        "and a non-zero exit.",
        "",
    ]
    for name, sub in commands.items():
        lines += [f"## `flexlab {name}`", "", sub.description or "", "", "```text"]
        lines += [sub.format_usage().strip(), "```", "", "| option | meaning | default |"]
        lines += ["|---|---|---|"]
        lines += [option_row(a) for a in sub._actions if a.dest != "help"]
        lines.append("")
    return "\n".join(lines)


def api_page(schema: dict[str, Any]) -> str:
    lines = [
        "# HTTP API (OpenAPI)",
        "",
        "Generated from the app's OpenAPI schema when the documentation is built: every route",
        "with its parameters, body and answers. The schema itself: [openapi.json](openapi.json);",
        "a running server shows it at `/docs` and `/redoc`. The contract in prose, with",
        "examples: [REST and websocket](rest.md).",
        "",
    ]
    by_tag: dict[str, list[str]] = {}
    for path, methods in schema["paths"].items():
        for method, op in methods.items():
            entry = [f"### `{method.upper()} {path}`", ""]
            if op.get("summary"):
                entry += [f"**{op['summary']}**", ""]
            if op.get("description"):
                entry += [op["description"].strip(), ""]
            params = op.get("parameters", [])
            if params:
                entry += ["| parameter | in | type | required |", "|---|---|---|---|"]
                for p in params:
                    kind = p.get("schema", {}).get("type", "")
                    entry.append(
                        f"| `{p['name']}` | {p['in']} | {kind} | {p.get('required', False)} |"
                    )
                entry.append("")
            body = op.get("requestBody", {}).get("content", {})
            for media, content in body.items():
                ref = content.get("schema", {}).get("$ref", "")
                entry += [
                    f"Body: `{media}` {('`' + ref.rsplit('/', 1)[-1] + '`') if ref else ''}",
                    "",
                ]
            codes = ", ".join(
                f"{code} {r.get('description', '')}" for code, r in op["responses"].items()
            )
            entry += [f"Answers: {codes}", ""]
            by_tag.setdefault((op.get("tags") or ["other"])[0], []).extend(entry)
    for tag, entries in by_tag.items():
        lines += [f"## {tag}", "", *entries]
    return "\n".join(lines)


def on_files(files: Files, config: Any) -> Files:
    global KNOWN
    commands = subcommands()
    schema = openapi()
    KNOWN = (
        {
            name: {o for a in sub._actions for o in a.option_strings}
            for name, sub in commands.items()
        },
        [_route_pattern(method, path) for path, ops in schema["paths"].items() for method in ops]
        + [re.compile(r"WEBSOCKET /ws/live(\?.*)?$")],
    )
    generated = {
        "reference/cli.md": cli_page(commands),
        "reference/api.md": api_page(schema),
        "reference/openapi.json": json.dumps(schema, indent=1),
        "reference/rest.md": API_MD.read_text(),
    }
    for path, content in generated.items():
        files.append(File.generated(config, path, content=content))
    return files


KNOWN: tuple[dict[str, set[str]], list[re.Pattern]] = ({}, [])


def _route_pattern(method: str, path: str) -> re.Pattern:
    """`GET /api/runs/{run_id}` matches `GET /api/runs/{id}` and `GET /api/runs/7`."""
    parts = [r"[^/]+" if p.startswith("{") else re.escape(p) for p in path.split("/")]
    return re.compile(rf"{method.upper()} {'/'.join(parts)}/?(\?.*)?$")


def on_page_markdown(markdown: str, page: Any, config: Any, files: Files) -> str:
    flags, routes = KNOWN
    for name, rest in COMMAND.findall(markdown):
        words = rest.split()
        if name not in flags and words and f"{name} {words[0]}" in flags:
            name, rest = f"{name} {words[0]}", rest.split(words[0], 1)[1]
        if name not in flags:
            if not any(known.startswith(name + " ") for known in flags):
                log.warning("%s: `flexlab %s` is no command", page.file.src_uri, name)
            continue
        for flag in FLAG.findall(rest.split("#")[0]):
            if flag not in flags[name]:
                log.warning("%s: `flexlab %s` has no %s", page.file.src_uri, name, flag)
    for method, path in ROUTE.findall(markdown):
        path = path.rstrip(".,;:")
        if path.count("}") > path.count("{"):
            path = path[:-1]  # the end of an inline JSON object
        route = f"{method} {path}"
        if path.startswith("/ws/"):
            route = "WEBSOCKET " + path
        if not any(p.match(route) for p in routes):
            log.warning("%s: %s is no route of the API", page.file.src_uri, route)
    return markdown
