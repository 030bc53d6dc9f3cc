"""The package's shape: one-way dependencies, controllers as entry-point plugins, a third-party plugin."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import sysconfig
import textwrap
import venv
from pathlib import Path

import pytest

from hydroarc_mj.control import registry

ROOT = Path(__file__).resolve().parent.parent
LIBRARY = ROOT / "hydroarc_mj"


def imported_modules(path: Path, top: bool = True) -> set[str]:
    """Every module a file imports, at any depth (inside functions too): top-level names, or (``top`` False)
    the full dotted names."""
    cut = (lambda name: name.split(".")[0]) if top else (lambda name: name)
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {cut(a.name) for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(cut(node.module))
    return names


LIBRARY_FILES = sorted(LIBRARY.rglob("*.py"))
CONTROLLER_FILES = sorted((ROOT / "controllers").glob("*.py"))
LAYERS = ("arm", "control", "run", "envs", "reports", "replay", "experiments", "verify")   # bottom to top, then cli


@pytest.mark.parametrize("path", LIBRARY_FILES, ids=lambda p: str(p.relative_to(LIBRARY)))
def test_library_imports_neither_controllers_nor_scripts(path):
    bad = imported_modules(path) & {"controllers", "hydroarc_controllers", "scripts"}
    assert not bad, f"{path.name} imports {bad}: dependencies run one way (controllers -> hydroarc_mj)"


@pytest.mark.parametrize("path", CONTROLLER_FILES + sorted((ROOT / "tests").rglob("*.py"))
                         + sorted((ROOT / "scripts").glob("*.py")), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_controllers_are_imported_by_their_installed_name(path):
    """``hydroarc_controllers``, never the folder's name ``controllers``: numba caches a compiled law beside its
    source under the module name that compiled it, and a cache written as ``controllers.valve_step`` fails every
    later run that imports it as installed (ModuleNotFoundError: No module named 'controllers')."""
    if path.name == "test_layout.py":
        return
    assert "controllers" not in imported_modules(path), f"{path.name}: import hydroarc_controllers, not controllers"


def imported_names(path: Path):
    """(module, name) of every ``from module import name`` in a file, at any depth."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module:
            for a in node.names:
                yield ("." * node.level) + node.module, a.name


@pytest.mark.parametrize("path", LIBRARY_FILES + CONTROLLER_FILES + sorted((ROOT / "tests").rglob("*.py")),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_underscore_name_is_imported_from_another_module(path):
    ours = ("hydroarc_mj", "hydroarc_controllers", ".")
    bad = [(m, n) for m, n in imported_names(path) if m.startswith(ours) and n.startswith("_")]
    assert not bad, f"{path.relative_to(ROOT)} imports private names {bad}"


@pytest.mark.parametrize("path", LIBRARY_FILES, ids=lambda p: str(p.relative_to(LIBRARY)))
def test_each_layer_imports_only_the_layers_below_it(path):
    """What import-linter's layers contract checks (pyproject.toml), seen file by file."""
    rel = path.relative_to(LIBRARY).parts
    if len(rel) < 2:
        return   # the package root: cli on top, the public names and the two documented aliases
    own = LAYERS.index(rel[0])
    for module in imported_modules(path, top=False):
        parts = module.split(".")
        if parts[0] == "hydroarc_mj" and len(parts) > 1 and parts[1] in LAYERS + ("cli",):
            layer = parts[1]
            assert layer != "cli" and LAYERS.index(layer) <= own, f"{'/'.join(rel)} imports {module}: upward"


def test_importing_the_package_and_its_help_load_neither_mujoco_nor_numba_nor_a_scenario():
    """``import hydroarc_mj`` and ``hydroarc --help`` compile no model and read no scenario file."""
    code = ("import sys, hydroarc_mj, hydroarc_mj.cli; from hydroarc_mj.run import cases; hydroarc_mj.cli.parser(); "
            "print(sorted(m for m in ('mujoco', 'numba', 'pydantic') if m in sys.modules), "
            "cases.get_case.cache_info().currsize)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.split() == ["[]", "0"], proc.stdout + proc.stderr


def test_the_documented_import_paths_are_the_same_objects():
    import hydroarc_mj
    from hydroarc_mj import controller, simulation
    from hydroarc_mj.control import controller as contract
    from hydroarc_mj.run import build

    assert simulation.run_case is build.run_case is hydroarc_mj.run_case
    assert controller.Controller is contract.Controller and controller.Kernel is contract.Kernel
    from hydroarc_mj.arm.plant import HydraulicArm

    assert hydroarc_mj.HydraulicArm is HydraulicArm
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        hydroarc_mj.nope  # noqa: B018


def test_the_import_check_sees_imports_inside_functions(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from controllers import observer\n    import scripts.x\n")
    assert imported_modules(f) >= {"controllers", "scripts"}


PLUGIN_PYPROJECT = """
[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"

[project]
name = "toy-hydroarc-plugin"
version = "0.0.1"

[project.entry-points."hydroarc.controllers"]
toy_p = "toy_plugin:ToyP"

[tool.setuptools]
py-modules = ["toy_plugin"]
"""

PLUGIN_MODULE = '''
"""A third-party controller: a proportional valve on the joint-angle error, nothing else."""
import numpy as np

from hydroarc_mj.control.controller import Controller


class ToyP(Controller):
    name = "toy_p"
    label = "toy proportional"

    def __init__(self, nominal, dt, kp=40.0):
        super().__init__(nominal, dt)
        self.kp = float(kp)

    def reset(self, t, meas):
        pass

    def update(self, t, meas):
        return -self.kp * (meas.q - meas.reference[0])
'''


@pytest.fixture(scope="module")
def plugin_venv(tmp_path_factory):
    """A fresh venv that sees this environment's packages (hydroarc included) and has the toy plugin
    installed into it like any third-party package (pip, its own dist-info and entry point)."""
    base = tmp_path_factory.mktemp("plugin")
    src = base / "toy_plugin_src"
    src.mkdir()
    (src / "pyproject.toml").write_text(textwrap.dedent(PLUGIN_PYPROJECT))
    (src / "toy_plugin.py").write_text(textwrap.dedent(PLUGIN_MODULE))
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    # this environment's site-packages as a site dir of the new venv (its .pth files, the editable
    # install of hydroarc among them, are processed)
    here = sysconfig.get_paths()["purelib"]
    Path(site, "outer_env.pth").write_text(f"import site; site.addsitedir({here!r})\n")
    pip = subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--target", site, str(src)],
                         capture_output=True, text=True, timeout=300)
    assert pip.returncode == 0, pip.stderr[-3000:]
    return python


def _hydroarc(python, *args, cwd):
    env = dict(os.environ, RERUN_ANALYTICS="0")
    env.pop("PYTHONPATH", None)
    return subprocess.run([str(python), "-m", "hydroarc_mj.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=600)


def test_third_party_plugin_runs_by_name_through_the_cli(plugin_venv, tmp_path):
    out = tmp_path / "out"
    proc = _hydroarc(plugin_venv, "run", "no_load", "--controller", "toy_p", "--duration", "0.6",
                     "--out", out, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "no_load-toy_p.npz").exists() and (out / "no_load-toy_p.json").exists()
    assert '"controller": "toy_p"' in proc.stdout
    # the study accepts it by name too (in one process, no recordings: quick)
    proc = _hydroarc(plugin_venv, "study", "--out", tmp_path / "study", "--case", "no_load", "--controller",
                     "toy_p", "observer", "--duration", "0.6", "--jobs", "1", "--no-record", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "toy_p" in (tmp_path / "study" / "summary.md").read_text()
    # and the plugin is not known to this environment (it lives in the venv only)
    assert "toy_p" not in registry.names()


def test_plugin_lists_and_refuses_an_unknown_option(plugin_venv, tmp_path):
    code = ("from hydroarc_mj.control import registry; from hydroarc_mj.run.build import run_case; "
            "print(registry.names()); print(registry.label('toy_p')); "
            "r = run_case('no_load', 'toy_p', duration=0.05, controller_options={'kp': 10.0}); print(r.controller)\n"
            "try:\n    run_case('no_load', 'toy_p', duration=0.05, controller_options={'gain': 1.0})\n"
            "except ValueError as e:\n    print('refused:', e)")
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    proc = subprocess.run([str(plugin_venv), "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert "'toy_p'" in lines[0] and "'observer'" in lines[0]
    assert lines[1] == "toy proportional" and lines[2] == "toy_p"
    assert ("refused: controller.gains.gain: controller 'toy_p': unknown option(s) ['gain']; its options are ['kp']"
            in lines[3])


def test_scripts_hold_no_library_code():
    for script in sorted((ROOT / "scripts").glob("*.py")):
        tree = ast.parse(script.read_text())
        defs = [n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))]
        assert len(defs) <= 1, f"{script.name} defines {defs}: library work belongs in the package"

