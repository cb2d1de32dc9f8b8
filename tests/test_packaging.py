"""The built wheel holds every subpackage: build it, install it into a fresh virtual environment
and import each subpackage from there (Ray workers may run from that wheel)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SUBPACKAGES = sorted(
    "carexplore." + p.parent.relative_to(ROOT / "carexplore").as_posix().replace("/", ".")
    for p in (ROOT / "carexplore").rglob("__init__.py")
    if p.parent != ROOT / "carexplore"
)


def _uv() -> list[str]:
    """uv as `uv run` started us (it sets $UV), else from PATH, else as a module."""
    if os.environ.get("UV"):
        return [os.environ["UV"]]
    if shutil.which("uv"):
        return [shutil.which("uv")]  # type: ignore[list-item]
    return [sys.executable, "-m", "uv"]


def test_wheel_installs_every_subpackage(tmp_path: Path) -> None:
    assert len(SUBPACKAGES) >= 7, SUBPACKAGES
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "carexplore", src / "carexplore",
                    ignore=shutil.ignore_patterns("__pycache__"))
    uv = _uv()
    drop = ("VIRTUAL_ENV", "UV_PROJECT_ENVIRONMENT")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    subprocess.run([*uv, "build", "--wheel", "--out-dir", str(tmp_path / "dist"), str(src)],
                   check=True, capture_output=True, env=env, timeout=300)
    wheels = list((tmp_path / "dist").glob("carexplore-*.whl"))
    assert len(wheels) == 1, wheels
    venv = tmp_path / "venv"
    subprocess.run([*uv, "venv", "--python", sys.executable, str(venv)],
                   check=True, capture_output=True, env=env, timeout=120)
    py = venv / "bin" / "python"
    subprocess.run([*uv, "pip", "install", "--python", str(py), str(wheels[0])],
                   check=True, capture_output=True, env=env, timeout=600)
    code = "import importlib, carexplore\n" + "".join(
        f"importlib.import_module({m!r})\n" for m in SUBPACKAGES
    ) + "print(carexplore.__file__)\n"
    out = subprocess.run([str(py), "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert str(venv) in out.stdout, f"imported from {out.stdout!r}, not the installed wheel"
    bench = subprocess.run([str(py), "-m", "carexplore.bench", "--help"], cwd=tmp_path,
                           capture_output=True, text=True, env=env, timeout=300)
    assert bench.returncode == 0, bench.stderr
    assert "beam" in bench.stdout and "location" in bench.stdout
