"""The bundled data files are found after a plain (non-editable) install.

Builds a wheel of the checkout, installs it into a private folder and imports
it from another working directory with only that folder on PYTHONPATH, so the
checkout's datasets/ cannot be what the readers find.
"""
from __future__ import annotations

import os
import shutil
import sysconfig
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# What the installed package must carry (pyproject.toml [tool.setuptools.package-data]).
EXPECTED_IN_WHEEL = (
    "pfep_graph/datasets/error_sources.csv",
    "pfep_graph/datasets/stations.csv",
    "pfep_graph/datasets/nominal_model.csv",
    "pfep_graph/datasets/nominal_ascent.h5",
    "pfep_graph/datasets/report_results/appendix_a_end.csv",
    "pfep_graph/datasets/report_results/table_5_1.csv",
)

# Symptoms of a build environment without the build backend (setuptools, or
# wheel for setuptools < 70.1, which has no bdist_wheel of its own).
MISSING_BACKEND = ("invalid command 'bdist_wheel'", "No module named 'setuptools'",
                   "No module named 'wheel'", "BackendUnavailable")

CHECK_SCRIPT = r"""
import sys
from pathlib import Path

site = Path(sys.argv[1]).resolve()
import pfep_graph
import pfep_graph.data as data
import pfep_graph.data.nominal as nominal

pkg = Path(pfep_graph.__file__).resolve()
assert pkg.is_relative_to(site), f"pfep_graph imported from {pkg}, not from {site}"
ddir = data.datasets_dir().resolve()
assert ddir.is_relative_to(site), f"datasets_dir() = {ddir} is not inside {site}"
assert len(data.load_stations()) == 9
assert len(data.load_error_sources()) == 30
g, t = data.load_nominal_model()
assert (len(g), len(t)) == (20, 34)
for name in data.REPORT_TABLES:
    assert len(data.load_report_table(name)) > 0, name
nom = nominal.load()
assert abs(nom.t_s[-1] - 565.985) < 1e-9, nom.t_s[-1]
assert Path(str(data.dataset_path(nominal.NOMINAL_FILE))).resolve().is_relative_to(site)
# every module of the checkout is in the wheel (not found through another path)
import importlib
for name in sys.argv[2].split(","):
    mod = importlib.import_module(name)
    where = Path(mod.__file__).resolve()
    assert where.is_relative_to(site), f"{name} imported from {where}, not from {site}: is its package listed in pyproject.toml?"
print("installed-data-ok", ddir)
"""


def _checkout_modules() -> list[str]:
    """Every module of the packages pfep_graph and factors in the checkout."""
    out = []
    for pkg in ("pfep_graph", "factors"):
        for p in sorted((REPO / pkg).rglob("*.py")):
            parts = list(p.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            if parts[-1] != "__main__":
                out.append(".".join(parts))
    return out


def _run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, **kw)


def _copy_checkout(dst: Path) -> Path:
    """Copy the checkout's sources (not its venv, VCS or build leftovers) so the
    build writes its build/ and *.egg-info into the copy, never into the
    working tree that another engineer is editing (a stale build/lib there
    would also leak deleted modules into later wheels)."""
    top_level = {".venv", ".git", "build", "dist", "tests", ".pytest_cache", ".hypothesis",
                 "pfep-graph-output"}

    def ignore(folder, names):
        skip = {n for n in names if n == "__pycache__" or n.endswith(".pyc")}
        if Path(folder).resolve() == REPO:   # leftovers only at the top, as in .gitignore
            skip |= {n for n in names if n in top_level or n.endswith(".egg-info")
                     or n.startswith("out") or n.endswith(".tmp")}
        return skip

    shutil.copytree(REPO, dst, ignore=ignore)
    return dst


def test_data_files_found_after_plain_install(tmp_path):
    """After `pip install` of the wheel into a private folder, imported from
    another working directory with only that folder on PYTHONPATH, the readers
    find every bundled data file inside the installed package."""
    src = _copy_checkout(tmp_path / "src")
    wheel_dir = tmp_path / "wheel"
    build = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                  "--no-index", "-w", str(wheel_dir), str(src)])
    if build.returncode != 0:
        out = build.stdout + build.stderr
        if any(s in out for s in MISSING_BACKEND):
            pytest.skip("cannot build a wheel without build isolation: the test venv lacks the "
                        "build backend (pyproject.toml requires setuptools>=68 and wheel; add "
                        "them to the 'test' extra). pip said: "
                        + next(line.strip() for line in out.splitlines()
                               if any(s in line for s in MISSING_BACKEND)))
        pytest.fail(f"pip wheel failed (exit {build.returncode}):\n{out[-4000:]}")
    wheels = sorted(wheel_dir.glob("pfep_graph-*.whl"))
    assert len(wheels) == 1, wheels
    with zipfile.ZipFile(wheels[0]) as zf:
        names = set(zf.namelist())
    missing = [n for n in EXPECTED_IN_WHEEL if n not in names]
    assert not missing, f"wheel lacks data files {missing}"
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc):     # setup.py's optional kernel: built wherever a compiler is
        assert any(n.startswith("pfep_graph/estimation/graph/_potter") and n.endswith(".so")
                   for n in names), "the wheel lacks the compiled filtered-history loop (_potter)"

    site = tmp_path / "site"
    inst = _run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index",
                 "--target", str(site), str(wheels[0])])
    assert inst.returncode == 0, inst.stdout + inst.stderr

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "PYTHONPATH": str(site),
           "PYTHONNOUSERSITE": "1", "HOME": str(elsewhere), "LANG": "C.UTF-8"}
    run = _run([sys.executable, "-c", CHECK_SCRIPT, str(site), ",".join(_checkout_modules())],
               cwd=elsewhere, env=env)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "installed-data-ok" in run.stdout
