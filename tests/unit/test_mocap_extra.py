"""``motioncapture`` is the ``[mocap]`` extra: without it ``swarm-mocap-bridge`` says so in
one line and exits 2, before it opens Zenoh or starts a reader; nothing else imports it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bridges.mocap import reader
from bridges.mocap.cli import main

ROOT = Path(__file__).resolve().parents[2]
LAB = ROOT / "examples" / "lab.toml"


@pytest.mark.parametrize(
    ("argv", "system"),
    [
        (["--config", str(LAB), "--system", "vicon", "--host", "127.0.0.1"], "vicon"),
        (["--config", str(LAB)], "vicon"),  # the file's lab.mocap.system
        (["--system", "mock", "--body", "epuck0=0"], "mock"),  # libmotioncapture's mock
    ],
)
def test_without_the_extra_the_bridge_names_it_in_one_line(
    argv: list[str], system: str, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    monkeypatch.setitem(sys.modules, "motioncapture", None)  # as if not installed
    assert not reader.client_installed()
    assert main(argv) == 2
    assert capsys.readouterr().err == (
        f"swarm-mocap-bridge: error: --system {system}: needs the mocap extra: "
        "pip install 'swarm-search[mocap]'\n"
    )


def test_a_child_that_cannot_import_it_names_the_extra_too(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "motioncapture", None)
    fatal, text = reader._classify(reader.ReaderSpec("vicon"), ImportError("no module"))
    assert fatal
    assert text.endswith("(pip install 'swarm-search[mocap]')")


def test_no_other_console_script_imports_motioncapture() -> None:
    """The packages every other script loads, imported in a fresh interpreter."""
    code = (
        "import sys\n"
        "import swarm_agent.cli, sim.cli, sim.harness.cli, sim.bench.cli, sim.fake_epuck.cli\n"
        "import bridges.epuck.cli, bridges.mocap.cli, bridges.supervisor.cli, bridges.calibrate\n"
        "import sim.maps.cli, sim.recording.cli\n"
        "print('motioncapture' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout  # fmt: skip
    assert out.strip() == "False"
