"""The package's layout: no import circle, no robot name outside the registry and the robots'
folders, files of a readable size, and MJCF models that an installed wheel finds."""

import ast
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "mjx_affordance"


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: pathlib.Path) -> set[str]:
    """Every mjx_affordance module ``path`` imports, at module level or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("mjx_affordance")}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("mjx_affordance"):
            for alias in node.names:  # ``from pkg import module`` names a module, or a name
                candidate = f"{node.module}.{alias.name}"
                found.add(candidate if _exists(candidate) else node.module)
    return found


def _exists(module: str) -> bool:
    path = PACKAGE.parent.joinpath(*module.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {name: {m for m in _imports(p) if m in modules and m != name}
            for name, p in modules.items()}  # fmt: skip


def test_no_import_circle():
    graph, state, cycles = _graph(), {}, []

    def visit(node, path):
        state[node] = "open"
        for child in sorted(graph[node]):
            if state.get(child) == "open":
                cycle = path[path.index(child) :] if child in path else [node]
                cycles.append([*cycle, child])
            elif child not in state:
                visit(child, [*path, child])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, cycles


def test_generic_code_reaches_robots_only_through_the_registry():
    """No module outside robots/ imports a robot, and none names one but the registry."""
    for path in PACKAGE.rglob("*.py"):
        relative = path.relative_to(PACKAGE)
        if relative.parts[0] == "robots" or relative.name == "registry.py":
            continue
        assert not any(m.startswith("mjx_affordance.robots") for m in _imports(path)), relative
        names = re.findall(r"""["'](reacher|hexapod)["']""", path.read_text())
        assert not names, (relative, names)


def test_every_robot_has_the_same_files():
    robots = [p for p in (PACKAGE / "robots").iterdir() if (p / "__init__.py").is_file()]
    expected = {"__init__.py", "config.py", "constants.py", "env.py", "networks.py", "learner.py",
                "dataset.py", "sim.py", "dynamics.py", "stages.py", "metrics.py", "figures.py",
                "affordances.py", "rl_env.py"}  # fmt: skip
    for robot in robots:
        assert expected <= {p.name for p in robot.glob("*.py")}, robot.name


def test_no_source_file_over_400_lines():
    sizes = {str(p.relative_to(PACKAGE)): len(p.read_text().splitlines())
             for p in PACKAGE.rglob("*.py")}  # fmt: skip
    assert max(sizes.values()) <= 400, {k: v for k, v in sizes.items() if v > 400}


@pytest.mark.slow
def test_an_installed_wheel_finds_the_mjcf_models(tmp_path):
    """The wheel built from this tree, installed outside it, loads both robots' MJCF."""
    wheels, site = tmp_path / "wheels", tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    subprocess.run([*pip, "wheel", "--no-deps", "-w", str(wheels), str(ROOT)], check=True)
    (wheel,) = wheels.glob("mjx_affordance-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True)
    script = (
        "import mjx_affordance, pathlib, sys\n"
        "from mjx_affordance import physics\n"
        "assert pathlib.Path(mjx_affordance.__file__).is_relative_to(sys.argv[1])\n"
        "print(physics.load_mj_model('arm.xml').nq, physics.load_mj_model('hexapod.xml').nq)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(site)], capture_output=True, text=True, cwd=tmp_path,
        env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split()[-2:] == ["8", "25"]


def test_a_source_checkout_finds_the_mjcf_models(monkeypatch):
    """With src/ on the path and the package not installed, the models come from assets/."""
    from mjx_affordance import physics

    def not_installed(name):
        raise ModuleNotFoundError(name)

    monkeypatch.setattr(physics.importlib.resources, "files", not_installed)
    assert physics.asset_path("arm.xml") == ROOT / "assets" / "arm.xml"
