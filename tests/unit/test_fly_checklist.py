"""Every command of docs/hardware.md's checklist, run in emulation: a lab can follow it literally.

Real hardware is replaced as docs/hardware.md says for the rehearsal: ``--link radio`` -> ``--link sim``,
``--mocap vicon --mocap-host HOST`` -> ``--mocap sim``, the robots files' URIs -> ``emu://<uav>``; ``--fast``
is added so the flights take seconds.
"""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("cflib")

from repro.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs/hardware.md"


def checklist_commands() -> list[str]:
    text = DOC.read_text()
    section = text[text.index("## Hardware checklist"):text.index("## What only real hardware can confirm")]
    return [c for c in re.findall(r"`([^`]+)`", section) if c.startswith(("repro ", "python -c"))]


def emulated(cmd: str, tmp: Path) -> str:
    cmd = cmd.replace("--mocap vicon --mocap-host HOST", "--mocap sim").replace("--link radio", "--link sim")
    cmd = cmd.replace("ROBOTS.toml", str(tmp / "ROBOTS.toml")).replace("ROBOT1.toml", str(tmp / "ROBOT1.toml"))
    cmd = cmd.replace("configs/", f"{ROOT}/configs/")
    if cmd.startswith("repro fly"):
        cmd += " --fast"
    return cmd


def test_the_checklist_names_real_files_and_valid_commands(tmp_path):
    cmds = checklist_commands()
    assert len(cmds) >= 8 and sum("--check-signs" in c for c in cmds) == 2 and any("--props-on" in c for c in cmds)
    assert "fly_hover.toml" not in DOC.read_text()  # main named a file that does not exist
    for c in cmds:
        for path in re.findall(r"configs/\S+\.(?:toml|yaml)", c):
            assert (ROOT / path).is_file(), path
        if c.startswith("repro "):
            from repro.cli import build_parser

            build_parser().parse_args(shlex.split(emulated(c, tmp_path))[1:])


@pytest.mark.slow
def test_every_checklist_command_runs_in_emulation(tmp_path, monkeypatch, capsys):
    example = (ROOT / "configs/fly/robots/ROBOTS.toml").read_text().replace("radio://0/80/2M/E7E7E7E70", "emu://")
    (tmp_path / "ROBOTS.toml").write_text(example)
    (tmp_path / "ROBOT1.toml").write_text(example[:example.index('[[robot]]\nname = "cf2"')])
    monkeypatch.chdir(tmp_path)
    for c in checklist_commands():
        cmd = emulated(c, tmp_path)
        if cmd.startswith("python -c"):
            out = subprocess.run([sys.executable, "-c", shlex.split(cmd)[2]], capture_output=True, text=True,
                                 cwd=tmp_path, check=True).stdout
            trim, n = (int(v) for v in out.strip("()\n").split(","))
            assert 40000 < trim < 48000 and n > 50, out
            continue
        if cmd.startswith("repro bench"):
            monkeypatch.chdir(ROOT)  # "from the repository root"
            rc = main(shlex.split(cmd)[1:])
            # the documented refusal of a ground station too slow for 7 vehicles (a loaded test machine)
            assert rc == 0 or (rc == 2 and "take-off refused: the loop's delay" in capsys.readouterr().err), cmd
            monkeypatch.chdir(tmp_path)
            continue
        assert main(shlex.split(cmd)[1:]) == 0, (cmd, capsys.readouterr())
    assert (tmp_path / "runs/triangle1/replay/summary.json").is_file()
