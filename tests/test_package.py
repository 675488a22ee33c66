"""The package as a user installs and imports it: one ``qrbench`` namespace in
site-packages, no test code installed, and the README's Python example running as written."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parent.parent


def test_the_distribution_installs_only_the_qrbench_package(tmp_path):
    target = tmp_path / "site"
    src = tmp_path / "src"  # a copy, so that the build writes nothing into the checkout
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "build", "out",
                                                             "*.egg-info", "__pycache__"))
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--target", str(target), str(src)], check=True, timeout=900,
                   capture_output=True)  # fmt: skip
    top = sorted(p.name for p in target.iterdir()
                 if not p.name.endswith(".dist-info") and p.name != "bin")  # fmt: skip
    assert top == ["qrbench"]
    files = [p.relative_to(target).as_posix() for p in (target / "qrbench").rglob("*.py")]
    assert not [f for f in files if Path(f).name.startswith("test_")], files
    assert {"qrbench/core/fem.py", "qrbench/harness.py", "qrbench/reports/build.py"} <= set(files)
    assert (target / "qrbench" / "cases" / "S0.toml").exists()
    assert (target / "qrbench" / "matrix.toml").exists()
    neutral = tmp_path / "elsewhere"
    (neutral / "benchmarks").mkdir(parents=True)  # a folder of the user's with such a name
    code = ("import importlib.util as u, qrbench; print(qrbench.__file__); "
            "print(qrbench.load_case('S0').L); "
            "print([u.find_spec(n) is None for n in ('solvers', 'reports')])")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run([sys.executable, "-c", code], cwd=neutral, env=env, check=True,
                         capture_output=True, text=True).stdout.split("\n")  # fmt: skip
    assert out[0].startswith(str(target)), out
    assert out[1] == "1.0" and out[2] == "[True, True]", out


def test_the_readme_python_example_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # it saves a figure
    text = (ROOT / "README.md").read_text()
    section = text.split("## Python API", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    exec(compile(code, "README.md", "exec"), {})  # noqa: S102 - the README's own example
    assert (tmp_path / "s0_fem.png").stat().st_size > 10_000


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
