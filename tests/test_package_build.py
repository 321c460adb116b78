"""The package builds: an sdist and a wheel that passes ``twine check``, installs into a fresh
venv and runs the exchange from another directory.

Nothing is downloaded: the build uses the installed setuptools (``--no-isolation``), the
fresh venv sees this environment's packages (numpy, Pinocchio, ...) through a ``.pth`` file,
and pip installs the wheel alone (``--no-deps --no-index``). The source tree is copied first,
so the build leaves nothing in it. Deselect with ``-m "not package"``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest

import wbqp

pytestmark = pytest.mark.package

ROOT = Path(__file__).resolve().parents[1]
IGNORE = shutil.ignore_patterns(
    ".git", ".venv", "venv", ".*_cache", "__pycache__", "*.egg-info", "build", "dist", "site",
    "figures", "*.npz",
)  # fmt: skip
VERSION = wbqp.__version__


def _env() -> dict[str, str]:
    """This environment without anything that would put the source tree on ``sys.path``.

    The installed wheel's numba cache is empty, and a first compile of the hierarchy's
    kernels takes about a minute: the fresh install runs the pure-Python path (the compiled
    one is tested in the suite's own environment).
    """
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1", PYTHONNOUSERSITE="1")
    env.update(WBQP_COMPILED="0")
    return env


def _run(args: list[str | Path], cwd: Path, timeout: float = 120) -> str:
    done = subprocess.run(
        [str(a) for a in args],
        cwd=cwd,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    assert done.returncode == 0, f"{args} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.fixture(scope="module")
def dist(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``python -m build`` of a copy of the tree: the sdist, then the wheel built from it."""
    work = tmp_path_factory.mktemp("build")
    source = work / "source"
    shutil.copytree(ROOT, source, ignore=IGNORE)
    out = work / "dist"
    _run([sys.executable, "-m", "build", "--no-isolation", "--outdir", out, source], work)
    return out


def test_sdist_holds_the_data_the_docs_and_the_tests(dist: Path) -> None:
    sdist = dist / f"wbqp-{VERSION}.tar.gz"
    with tarfile.open(sdist) as archive:
        names = {n.split("/", 1)[1] for n in archive.getnames() if "/" in n}
    for needed in (
        "PKG-INFO",
        "pyproject.toml",
        "README.md",
        "CHANGELOG.md",
        "mkdocs.yml",
        "wbqp/__init__.py",
        "robots/planar_bimanual.toml",
        "robots/alex_psyonic_hands.toml",
        "robots/planar_bimanual/planar_bimanual.urdf",
        "robots/planar_bimanual/build_urdf.py",
        "scenarios/object_exchange.toml",
        "scenarios/object_exchange_tight.toml",
        "docs/index.md",
        "docs/viewer.png",
        "tests/test_package_build.py",
    ):
        assert needed in names, needed
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]


def test_wheel_holds_the_package_data_and_passes_twine_check(dist: Path) -> None:
    wheel = dist / f"wbqp-{VERSION}-py3-none-any.whl"
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        entry_points = archive.read(f"wbqp-{VERSION}.dist-info/entry_points.txt").decode()
        metadata = archive.read(f"wbqp-{VERSION}.dist-info/METADATA").decode()
    for needed in (
        "wbqp/py.typed",
        "wbqp/cli.py",
        "wbqp/robots/planar_bimanual.toml",
        "wbqp/robots/alex_psyonic_hands.toml",
        "wbqp/robots/planar_bimanual/planar_bimanual.urdf",
        "wbqp/scenarios/object_exchange.toml",
        "wbqp/scenarios/object_exchange_tight.toml",
    ):
        assert needed in names, needed
    assert not [n for n in names if n.startswith(("tests/", "docs/"))]
    assert "wbqp = wbqp.cli:main" in entry_points
    assert f"\nVersion: {VERSION}\n" in metadata  # the one version, wbqp.__version__
    report = _run(
        [sys.executable, "-m", "twine", "check", "--strict", *sorted(dist.iterdir())], dist
    )
    assert report.count("PASSED") == 2, report


def _expose_this_environment(venv_python: Path) -> None:
    """Let the fresh venv import this environment's packages, but not an editable wbqp.

    ``--system-site-packages`` gives the base interpreter's packages; the ones of this
    (virtual) environment come from a ``.pth`` file that adds its site directories and runs
    their ``.pth`` files (compiled packages such as Pinocchio need theirs), except the
    editable-install finder, which would map ``wbqp`` back to the source tree.
    """
    site_dir = _run(
        [venv_python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        venv_python.parent,
    ).strip()
    ours = list(dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib")))
    helper = (
        "import os\nimport site\nimport sys\n\n"
        f"for directory in {ours!r}:\n"
        "    if os.path.isdir(directory) and directory not in sys.path:\n"
        "        sys.path.append(directory)\n"
        "        for name in sorted(os.listdir(directory)):\n"
        "            if name.endswith('.pth') and not name.startswith('__editable__'):\n"
        "                site.addpackage(directory, name, None)\n"
    )
    Path(site_dir, "_wbqp_test_parent_environment.py").write_text(helper)
    Path(site_dir, "_wbqp_test_parent_environment.pth").write_text(
        "import _wbqp_test_parent_environment\n"
    )


def test_wheel_installs_in_a_fresh_venv_and_runs_the_exchange_from_elsewhere(
    dist: Path, tmp_path: Path
) -> None:
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", venv], tmp_path)
    python = venv / "bin" / "python"
    _expose_this_environment(python)
    wheel = dist / f"wbqp-{VERSION}-py3-none-any.whl"
    install = [python, "-m", "pip", "install", "--no-deps", "--no-index", "--force-reinstall"]
    _run([*install, "--quiet", wheel], tmp_path)

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = _run(
        [
            python,
            "-c",
            "import wbqp, wbqp.scenario, wbqp.model.profile as p; print(wbqp.__file__); "
            "print(wbqp.scenario.bundled_scenarios()['object_exchange']); "
            "print(p.bundled_profiles()['planar_bimanual']); print(wbqp.__version__)",
        ],
        elsewhere,
    ).split()
    installed = venv.resolve()
    for path in where[:3]:  # the installed package and its data, not the source tree
        assert Path(path).resolve().is_relative_to(installed), where
        assert not Path(path).resolve().is_relative_to(ROOT), where
    assert where[3] == VERSION

    out = _run(
        [venv / "bin" / "wbqp", "run", "object_exchange", "--duration", "0.1", "--quiet"],
        elsewhere,
    )
    assert "object_exchange: hqp (proxqp)" in out
    assert "force closure eps_f" in out
    assert list(elsewhere.iterdir()) == []  # nothing written where it ran
