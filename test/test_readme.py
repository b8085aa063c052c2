"""The README's commands are the ones CI runs."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command():
    readme = ROOT.joinpath("README.md").read_text().splitlines()
    commands = [line.strip() for line in readme if line.startswith("    python3 -m venv")]
    assert len(commands) >= 2, "README must open with the setup+run and setup+test commands"
    ci = ROOT.joinpath(".ci", "run").read_text().splitlines()
    assert commands[1] in [line.strip() for line in ci]
    assert "pytest" in commands[1]
