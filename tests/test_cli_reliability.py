"""The CLI's guarantees on bad input, outputs and run directories (README "Reliability"):
one clear message naming its source and exit status 2, nothing overwritten without
--force, nothing left half-made. In-process (`cli.main`) where the process boundary does
not matter, so each test pays no interpreter start-up."""

from __future__ import annotations

from pathlib import Path

import pytest

from robopursuit.cli import main

PEN = '''
[arena]
map = """
%%%%%%%%%
%P..G% G%
%%%%%%%%%
"""
'''


def test_a_world_warning_is_one_line_naming_the_command(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    world = tmp_path / "pen.toml"
    world.write_text(PEN, encoding="utf-8")
    assert main(["run", str(world), "--episodes", "1", "--json"]) == 0
    err = capsys.readouterr().err
    assert err.startswith(f"robopursuit run: warning: {world}: [pursuers] starts: pursuer_1 "
                          "can never reach the evader")
    assert "warnings.warn" not in err and len(err.strip().splitlines()) == 1
