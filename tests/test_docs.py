"""The documentation site: it builds in strict mode (a broken link, a missing page or a
stale reference to a command's flag or an API route fails), the scripting guide's examples
run as they stand against a live server, every screenshot it shows is one a browser test
takes, and the README stays a short entry page."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from bench.served import TOKEN, serve

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
MKDOCS = Path(sys.executable).with_name("mkdocs")
IMAGE = re.compile(r"!\[[^\]]*\]\(([^)\s]+\.png)\)")
SHOT = re.compile(r'screenshot\(page, "([\w-]+)"\)')
README_MAX_LINES = 150
PNG = b"\x89PNG\r\n\x1a\n"


def pages() -> list[Path]:
    return sorted(p for p in DOCS.rglob("*.md") if "hooks" not in p.parts)


def test_the_site_builds_in_strict_mode(tmp_path):
    built = subprocess.run(
        [str(MKDOCS), "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        env=os.environ | {"PYTHONPATH": str(ROOT), "NO_MKDOCS_2_WARNING": "1"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert built.returncode == 0, built.stderr
    site = tmp_path / "site"
    for generated in ("reference/cli.html", "reference/api.html"):
        assert (site / generated).is_file(), generated
    cli = (site / "reference/cli.html").read_text()
    assert "--data-dir" in cli and "flexlab commission" in cli
    assert "/api/runs/{run_id}" in (site / "reference/api.html").read_text()


def test_every_shown_screenshot_is_taken_by_a_browser_test():
    taken = {
        m
        for p in (ROOT / "tests" / "browser").glob("test_*.py")
        for m in SHOT.findall(p.read_text())
    }
    shown = set()
    for page in pages():
        for image in IMAGE.findall(page.read_text()):
            path = (page.parent / image).resolve()
            assert path.is_file(), f"{page.relative_to(ROOT)} shows a missing {image}"
            assert path.read_bytes().startswith(PNG), f"{image} is no screenshot yet"
            shown.add(path.stem)
    committed = {p.stem for p in (DOCS / "images").glob("*.png")}
    assert shown <= taken, f"not taken by any browser test: {shown - taken}"
    assert committed == shown, f"committed but not shown: {committed - shown}"


def test_the_scripting_guide_runs_against_a_live_server():
    blocks = re.findall(r"```python\n(.*?)```", (DOCS / "scripting.md").read_text(), re.S)
    assert len(blocks) >= 5
    with serve(FLEXLAB_REALTIME="false", FLEXLAB_WORKER_SPARE="false") as (base, _):
        os.environ["FLEXLAB_URL"], os.environ["FLEXLAB_TOKEN"] = base, TOKEN
        namespace: dict = {}
        try:
            for number, block in enumerate(blocks, 1):
                exec(compile(block, f"scripting.md block {number}", "exec"), namespace)
        finally:
            del os.environ["FLEXLAB_URL"], os.environ["FLEXLAB_TOKEN"]


def test_the_readme_is_a_short_entry_page():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= README_MAX_LINES
    assert "make run" in readme and "make test" in readme and "make docs" in readme
    assert len(IMAGE.findall(readme)) == 1


TICKET = re.compile("issue [0-9]|" + "§ ?[0-9]", re.I)
PRODUCT = ("frontend", "docs", "backend", "hardware", "bench", "tests", "migrations")


def test_the_product_names_features_not_tickets():
    """Pages, README, docs and the code's docstrings and comments name features."""
    files = [ROOT / "README.md", ROOT / "pyproject.toml"] + [
        p
        for folder in PRODUCT
        for p in (ROOT / folder).rglob("*")
        if p.suffix in (".py", ".md", ".html", ".js", ".css") and "__pycache__" not in p.parts
    ]
    found = [
        f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
        for p in files
        for n, line in enumerate(p.read_text().splitlines(), 1)
        if TICKET.search(line)
    ]
    assert found == [], "\n".join(found)
