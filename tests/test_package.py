"""The package as a user installs and imports it: one ``qrbench`` namespace in
site-packages, no test code installed, and the README's Python example running as written."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import matplotlib
import pandas as pd

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parent.parent


def test_the_distribution_installs_only_the_qrbench_package(tmp_path):
    """Into a fresh virtual environment (third-party packages borrowed from this one by a
    .pth entry, so nothing is downloaded but the build backend): one package, qrbench, and
    from a neutral folder only qrbench imports, not solvers, benchmarks or reports."""
    src = tmp_path / "src"  # a copy, so that the build writes nothing into the checkout
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "build", "out",
                                                             "*.egg-info", "__pycache__"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], check=True, capture_output=True,
                          text=True).stdout.strip()  # fmt: skip
    ours = sysconfig.get_paths()["purelib"]
    Path(site, "borrowed_dependencies.pth").write_text(ours + "\n")
    subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", str(src)],
                   check=True, timeout=900, capture_output=True)  # fmt: skip
    record = next(Path(site).glob("qrbench-*.dist-info")) / "RECORD"
    top = {line.split(",")[0].split("/")[0] for line in record.read_text().splitlines()}
    top = {t for t in top if not t.endswith(".dist-info") and t not in ("..", "__pycache__")}
    assert top == {"qrbench"}, top
    files = [line.split(",")[0] for line in record.read_text().splitlines()]
    assert not [f for f in files if Path(f).name.startswith("test_")], files
    assert {"qrbench/solvers/fem/moving_node.py", "qrbench/harness/runner.py",
            "qrbench/reports/build.py", "qrbench/reports/templates/report.html",
            "qrbench/cases/S0.toml", "qrbench/harness/matrix.toml",
            "qrbench/checks/gate.toml"} <= set(files)  # fmt: skip
    code = ("import importlib.util as u, qrbench; print(qrbench.__file__); "
            "print(qrbench.load_case('S0').L); "
            "print([u.find_spec(n) is None for n in ('solvers', 'benchmarks', 'reports')])")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    neutral = tmp_path / "neutral"
    mine = tmp_path / "project"
    (mine / "benchmarks").mkdir(parents=True)  # a user's folder with a benchmarks/ of its own
    neutral.mkdir()
    for where, hidden in ((neutral, "[True, True, True]"), (mine, "[True, False, True]")):
        out = subprocess.run([str(py), "-c", code], cwd=where, env=env, check=True,
                             capture_output=True, text=True).stdout.split("\n")  # fmt: skip
        assert out[0].startswith(site), out
        assert out[1] == "1.0" and out[2] == hidden, out


def test_the_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = doc_block("README.md", "## Python", "python")
    exec(compile(code, "README.md", "exec"), {})  # noqa: S102 - the README's own example
    assert capsys.readouterr().out.startswith("completed ")


def test_the_readme_commands_are_the_cli_s():
    """Each command line of the README parses as the CLI's parser has it (a renamed option
    fails here; the docs' tutorials run theirs, tests/test_docs.py)."""
    import shlex

    from qrbench.cli.args import build_parser

    lines = doc_block("README.md", "## Three commands", "sh").splitlines()
    assert len(lines) == 3
    for line in lines:
        words = shlex.split(line.partition("#")[0])
        assert words[0] == "qrbench"
        build_parser().parse_args(words[1:])


def test_every_cited_document_exists():
    """Code, tests and docs cite the model document by its path in this repository
    (docs/MODEL.md), and every docs/ file they cite exists."""
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.split()  # fmt: skip
    missing, bare = [], []
    for name in tracked:
        if not name.endswith((".py", ".md", ".toml")):
            continue
        text = (ROOT / name).read_text()
        missing += [f"{name}: {c}" for c in re.findall(r"docs/[\w./-]*\w\.md", text)
                    if not (ROOT / c).exists()]  # fmt: skip
        bare += [name for _ in re.findall(r"(?<![\w/])MODEL\.md", text)]
    assert (ROOT / "docs/MODEL.md").exists()
    assert not missing, missing
    assert not bare, bare


def doc_block(page: str, after: str, kind: str) -> str:
    """The first ```kind block of ``page`` (a path from the repository's root) after the
    text ``after``."""
    text = (ROOT / page).read_text().split(after, 1)[1]
    return text.split(f"```{kind}\n", 1)[1].split("```", 1)[0]


PLUGIN = ("docs/tutorials/plugin.md", "# Writing a plug-in")  # the tutorial and its title


def test_the_plugin_tutorial_is_complete_and_runs(tmp_path, monkeypatch, capsys):
    """The plug-in section's files as they stand, registered by their own pyproject's
    entry point (pip's part done by hand: a dist-info with that entry point), then the
    section's commands: a run and a quick bench in which it takes part."""
    import shlex
    import tomllib

    from conftest import install_plugin

    from qrbench.cli.main import main

    page, section = PLUGIN
    project = tomllib.loads(doc_block(page, section, "toml"))
    entries = project["project"]["entry-points"]["qrbench.solvers"]
    source = doc_block(page, section, "python")
    (name, target), = entries.items()
    module = target.split(":")[0]
    install_plugin(tmp_path, monkeypatch, project["project"]["name"], module, source,
                   f"{name} = {target}")  # fmt: skip
    monkeypatch.chdir(tmp_path)
    commands = [shlex.split(line) for line in doc_block(page, section, "sh").splitlines()]
    assert commands[0][:2] == ["pip", "install"]
    for command in commands[1:]:
        assert command[0] == "qrbench" and main(command[1:]) == 0, capsys.readouterr().err
    rows = pd.read_csv(tmp_path / "mine" / "results.csv")
    mine = rows[rows["solver"] == name]
    assert len(mine) > 0 and (mine["status"] == "completed").all()
    sys.modules.pop(module, None)


def contract_names() -> set[str]:
    """Every name of the solver contract: the classes a plug-in imports, Solver's class data
    and methods, and the fields of what its hooks return and of the optional hints."""
    import dataclasses

    from qrbench.solvers.base import PeriodicStepper, Solver
    from qrbench.solvers.hints import Hints
    from qrbench.solvers.results import Raw, Verdict

    names = {"Solver", "Raw", "Verdict", "Hints", "PeriodicStepper"}
    for cls in (Solver, PeriodicStepper):
        names |= {n for n in dir(cls) if not n.startswith("_")} | set(cls.__annotations__)
    for record in (Raw, Verdict, Hints):
        names |= {f.name for f in dataclasses.fields(record)}
    return names


def test_the_plugin_tutorial_uses_few_names_of_the_contract():
    """A new user met about 23 names writing the README's plug-in; it is held to ten, and
    the tutorial says which."""
    import ast

    tree = ast.parse(doc_block(*PLUGIN, "python"))
    used = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            used.add(node.id)
        elif isinstance(node, ast.Attribute):
            used.add(node.attr)
        elif isinstance(node, ast.keyword) and node.arg:
            used.add(node.arg)
        elif isinstance(node, ast.FunctionDef):
            used.add(node.name)
        elif isinstance(node, ast.ImportFrom):
            used |= {alias.name for alias in node.names}
    mine = used & contract_names()
    assert len(mine) <= 10, sorted(mine)
    said = (ROOT / PLUGIN[0]).read_text().split("names of the contract (", 1)[1].split(")")[0]
    assert {w.strip("` \n") for w in said.split(",")} == mine, sorted(mine)
