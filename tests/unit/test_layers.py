"""The import layers, checked on the source (every `import` and `from ... import`, also those
under `if TYPE_CHECKING:` and inside functions):

- drivers import neither station nor sim_devices (a driver knows its device only);
- the station core (station/ but daemon, cli, tools, demo) imports neither station.daemon
  nor station.cli: the daemon and the CLI are built on the core, never the other way;
- nothing in station/ or drivers/ imports sim_devices (real or simulated is chosen by config);
- sim_devices import no drivers (the simulated devices speak the wire protocols themselves);
- sim_devices never import the code the sim checks: nothing of station.kinematics (the truth
  robot has its own kinematics; offline programming is station/tools/offline_programming.py),
  and of station.vision and station.calibration only the file schemas and messages listed in
  SIM_READS (each with its reason), never a projection, estimator or calibration step.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NOT_CORE = (
    "station/daemon/",
    "station/cli/",
    "station/hmi/",
    "station/plant/",
    "station/tools/",
    "station/demo.py",
)


CHECKED_CODE = ("station.kinematics", "station.vision", "station.calibration")
# (sim file, station module) still imported, 2026-12-16: config readers and a message type, not
# the estimators. camera_render/world read the sensor file through the station's schema (issue 14
# item 3 asks the renderer for its own; s3-sensorcal's area); world reads the artefact
# certificate; operator takes the station's operator prompts.
SIM_READS = {
    ("sim_devices/camera_render.py", "station.vision.sensor"),
    ("sim_devices/world.py", "station.vision.sensor"),
    ("sim_devices/world.py", "station.calibration.artefact_config"),
    ("sim_devices/operator.py", "station.calibration.procedure"),
}


def imported_modules(source: str, package: str) -> set[str]:
    """Absolute module names imported by `source`, a module of `package` (relative imports
    resolved)."""
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                out.add(".".join([*base, node.module] if node.module else base))
            elif node.module:
                out.add(node.module)
    return out


def sources(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def forbidden_imports(modules: set[str], forbidden: tuple[str, ...]) -> list[str]:
    """The modules that are a forbidden package or in one, sorted."""
    return sorted(m for m in modules if any(m == f or m.startswith(f + ".") for f in forbidden))


def violations(files: list[Path], forbidden: tuple[str, ...]) -> list[str]:
    """`file: module` for every import of a forbidden package (or a module in it)."""
    out = []
    for path in files:
        name = path.relative_to(ROOT)
        package = ".".join(name.parts[:-1])
        for module in forbidden_imports(imported_modules(path.read_text(), package), forbidden):
            out.append(f"{name}: {module}")
    return out


def station_core() -> list[Path]:
    return [p for p in sources("station") if not str(p.relative_to(ROOT)).startswith(NOT_CORE)]


@pytest.mark.parametrize(
    ("files", "forbidden"),
    [
        pytest.param(sources("drivers"), ("station", "sim_devices"), id="drivers"),
        pytest.param(
            station_core(),
            ("station.daemon", "station.cli", "station.hmi", "station.plant", "station.tools"),
            id="station-core",
        ),
        pytest.param(sources("station"), ("sim_devices",), id="station-no-sim"),
        pytest.param(sources("sim_devices"), ("drivers",), id="sim-no-drivers"),
    ],
)
def test_layer(files: list[Path], forbidden: tuple[str, ...]) -> None:
    assert files, "no sources found"
    assert violations(files, forbidden) == []


def test_the_sim_never_imports_the_code_it_checks() -> None:
    files = sources("sim_devices")
    assert files, "no sources found"
    found = [tuple(v.split(": ")) for v in violations(files, CHECKED_CODE)]
    assert [v for v in found if v not in SIM_READS] == []
    assert not [v for v in found if v[1].startswith("station.kinematics")]


def test_the_check_sees_imports_in_every_form() -> None:
    """A type-only import, one inside a function and a relative one all count."""
    source = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from station.daemon.cycle import run_cycle\n"
        "def f():\n    import sim_devices.world\n"
        "from ..daemon import service\n"
        "from . import cell\n"
    )
    modules = imported_modules(source, "station.calibration")
    assert "station.calibration" in modules  # `from . import cell`
    assert forbidden_imports(modules, ("station.daemon", "sim_devices")) == [
        "sim_devices.world",
        "station.daemon",
        "station.daemon.cycle",
    ]
