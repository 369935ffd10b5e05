"""docs/guide.md section 6 ("Your own mission") runs as written: its TOML files are written
where it says, its commands run in that folder and succeed, and the outputs it names exist."""
from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

from pfep_graph import cli

REPO = Path(__file__).resolve().parents[1]


def _section(title: str) -> str:
    text = (REPO / "docs" / "guide.md").read_text(encoding="utf-8")
    start = text.index(f"## {title}")
    nxt = text.find("\n## ", start + 1)
    return text[start:] if nxt < 0 else text[start:nxt]


def test_guide_mission_section_runs(tmp_path, monkeypatch, capsys):
    sec = _section("6. Your own mission")
    blocks = re.findall(r"```(\w+)\n(.*?)```", sec, flags=re.S)
    monkeypatch.chdir(tmp_path)
    n_cmd = 0
    for lang, body in blocks:
        if lang == "toml":
            name = body.splitlines()[0].lstrip("# ").strip()
            (tmp_path / name).write_text(body, encoding="utf-8")
            continue
        for line in body.strip().splitlines():
            argv = shlex.split(line)
            if argv[0] == "python":
                subprocess.run([sys.executable] + argv[1:], check=True, cwd=tmp_path, timeout=120)
            else:
                assert argv[0] == "pfep-graph", line
                assert cli.main(argv[1:] + ["-q"]) == 0, (line, capsys.readouterr().err)
                n_cmd += 1
    assert n_cmd >= 5
    out = capsys.readouterr().out
    assert "case radar_only" in out
    md = (tmp_path / "my_run" / "mission_information.md").read_text()
    assert "MY-RADAR range_rate" in md and "without MY-THEO" in md
    assert (tmp_path / "my_sweep" / "sweep_my-range_10.csv").is_file()
    assert (tmp_path / "my_rec" / "report.html").is_file()
    # what the guide says of the same flight with the report's mission
    assert cli.main(["reconstruct", "my_flight.h5", "--out", "x", "-q"]) == 2
    assert "the flight's station 'MY-RADAR' is not a tracker of mission 'tr-da1569'" in \
        capsys.readouterr().err
