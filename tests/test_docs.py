"""The documentation's tutorials run as written: each page's ```console commands (the lines
after "$ ", continuation lines joined, each expecting exit 0 unless its comment says
"exit N") and its ```python blocks, in the page's order, in an empty folder. A renamed
option or a changed name in the API fails here. The plug-in tutorial, which installs a
package, runs in tests/test_package.py."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from qrbench.cli.main import main

DOCS = Path(__file__).resolve().parent.parent / "docs"
PAGES = ["getting-started.md", "tutorials/reproduce-paper.md", "tutorials/accuracy.md",
         "tutorials/sweeps.md", "tutorials/python-api.md"]  # fmt: skip
# what a page's run must leave behind, beyond its exit codes
LEAVES = {"getting-started.md": ["s1.gif", "l0_fft.csv", "s1_loads.csv", "mine/results.csv"],
          "tutorials/reproduce-paper.md": ["s0_fem.png", "paper/index.html"],
          "tutorials/sweeps.md": ["s0_sweep.parquet", "s0_sweep.png", "s0_floquet.png"],
          "tutorials/python-api.md": ["s0_fem.png"]}  # fmt: skip


def steps(page: str) -> list[tuple[str, object]]:
    """The page's runnable blocks in order: ("python", code) or ("command", (args, exit))."""
    found = []
    text = (DOCS / page).read_text()
    for kind, body in re.findall(r"^```(console|python)\n(.*?)^```", text, re.S | re.M):
        if kind == "python":
            found.append(("python", body))
            continue
        for line in body.replace("\\\n", " ").splitlines():
            if not line.startswith("$ "):
                continue  # a command's printed output, shown, not compared
            command, _, comment = line[2:].partition("#")
            code = re.search(r"exit (\d+)", comment)
            words = shlex.split(command)
            assert words[0] == "qrbench", f"{page}: {line}"
            found.append(("command", (words[1:], int(code.group(1)) if code else 0)))
    return found


def test_every_tutorial_page_is_run_here():
    """A new page of docs/tutorials/ is run by this module or by the plug-in's test."""
    pages = {f"tutorials/{p.name}" for p in (DOCS / "tutorials").glob("*.md")}
    assert pages - {"tutorials/index.md", "tutorials/plugin.md"} <= set(PAGES)


@pytest.mark.parametrize("page", PAGES)
def test_the_page_runs_as_written(page, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    found = steps(page)
    assert found, f"{page}: nothing to run"
    namespace: dict = {}
    for kind, what in found:
        if kind == "python":
            exec(compile(what, page, "exec"), namespace)  # noqa: S102 - the page's own code
        else:
            args, code = what
            assert main(args) == code, (args, capsys.readouterr().err[-2000:])
    for name in LEAVES.get(page, []):
        assert (tmp_path / name).stat().st_size > 0, name


def test_the_api_reference_names_every_public_name_and_library_module():
    import pkgutil

    import qrbench
    import qrbench.solvers

    text = (DOCS / "reference" / "api.md").read_text()
    missing = [n for n in qrbench.__all__ if n != "__version__" and f"qrbench.{n}\n" not in text]
    modules = pkgutil.walk_packages(qrbench.solvers.__path__, "qrbench.solvers.")
    missing += [m.name for m in modules if not m.ispkg and f"automodule:: {m.name}\n" not in text]
    assert not missing, missing


# measured times in a comment, a docstring or the Makefile go stale there: the obvious forms
# (the calibrated unit, the calibration loop's time "x 1 ms", is a definition)
MEASURED = re.compile(r"\btook [0-9]|(?<!x )(?<!times )\b[0-9](\.[0-9]+)? ?ms\b")


def test_no_measured_time_in_the_code_or_the_makefile():
    root = DOCS.parent
    sources = [p for d in ("solvers", "benchmarks", "reports") for p in (root / d).rglob("*.py")
               if "out" not in p.relative_to(root).parts]  # fmt: skip
    found = []
    for path in [*sources, root / "Makefile"]:
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if MEASURED.search(line):
                found.append(f"{path.relative_to(root)}:{number}: {line.strip()}")
    assert not found, "\n".join(found)


# in a page's prose a measured time or speed ratio goes stale the same way; it belongs on a
# dated page of docs/measurements/ or in a block the harness regenerates. A measurement has
# digits a definition lacks: "took 3", "0.59 ms", "x1.23", where a rule says "1 ms", "x1.5".
PROSE = re.compile(r"\btook [0-9]|\b[0-9]+\.[0-9]+ ?(ms|us|ns|µs)\b|\bx[0-9]+\.[0-9]{2}\b")
GENERATED = re.compile(r"<!-- qrbench:(\w+) -->.*?<!-- /qrbench:\1 -->", re.S)


def test_no_measured_time_in_the_prose_of_the_readme_or_the_docs():
    root = DOCS.parent
    pages = [root / "README.md", *(p for p in DOCS.rglob("*.md") if "measurements" not in p.parts)]
    found = []
    for path in pages:
        prose = GENERATED.sub(lambda m: "\n" * m.group(0).count("\n"), path.read_text())
        for number, line in enumerate(prose.splitlines(), 1):
            if PROSE.search(line):
                found.append(f"{path.relative_to(root)}:{number}: {line.strip()}")
    assert not found, "\n".join(found)


def test_no_cli_help_holds_a_restructuredtext_substitution():
    """The CLI reference renders every option's help as reStructuredText, where |name| is a
    substitution: one undefined failed the docs build in CI, which make test does not run
    (a "max |v_tip|" in sweep's --chart)."""
    import argparse

    from qrbench.cli.args import build_parser

    substitution = re.compile(r"(?<![|\w])\|[^|\s](?:[^|]*[^|\s])?\|(?![|\w])")
    parsers = [build_parser()]
    found = []
    while parsers:
        parser = parsers.pop()
        texts = [parser.description or "", parser.epilog or ""]
        for action in parser._actions:
            texts.append(action.help or "")
            if isinstance(action, argparse._SubParsersAction):
                parsers.extend(action.choices.values())
        found += [t for t in texts if substitution.search(t)]
    assert not found, found
