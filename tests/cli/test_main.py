import json
import subprocess
import sys

import numpy as np
import pytest

from semrecon import __version__
from semrecon.cli import main
from semrecon.cli.main import build_parser
from tests.core.test_dataset import _tiny_dataset

#: The subcommands' names, from the parser's subparsers action (argparse has no public way).
SUBCOMMAND_NAMES = sorted(next(action.choices for action in build_parser()._actions
                               if isinstance(action.choices, dict)))


def test_version_and_help(capsys):
    try:
        main(["--version"])
    except SystemExit as done:
        assert done.code == 0
    assert __version__ in capsys.readouterr().out


def test_console_script_runs():
    result = subprocess.run([sys.executable, "-m", "semrecon.cli.main", "--help"],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0 and "commands" in result.stdout


@pytest.mark.parametrize("command", [None, *SUBCOMMAND_NAMES])
def test_every_help_page_renders(command, capsys):
    # argparse formats help texts with %: a literal "0.55 %" in one option's text broke
    # `semrecon train --help` with a TypeError.
    with pytest.raises(SystemExit) as done:
        main(["--help"] if command is None else [command, "--help"])
    assert done.value.code == 0
    assert "usage: semrecon" in capsys.readouterr().out


def test_usage_error_exits_2(capsys):
    try:
        main(["info"])
    except SystemExit as done:
        assert done.code == 2


def test_info_json_and_table(tmp_path, capsys):
    from semrecon.core import write_dataset

    dataset, images, masks = _tiny_dataset()
    write_dataset(dataset, tmp_path / "ds", images=images, masks=masks)
    assert main(["info", str(tmp_path / "ds"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["kind"] == "rotation" and summary["count"] == 3
    assert [f["angle_deg"] for f in summary["frames"]] == [0.0, 1.0, 2.0]
    assert all(np.isclose(f["pixel_size_nm"], 100.0) for f in summary["frames"])
    assert main(["info", str(tmp_path / "ds")]) == 0
    assert "rotation series, 3 frames" in capsys.readouterr().out


def test_bad_dataset_exits_1_with_one_line(tmp_path, capsys):
    assert main(["info", str(tmp_path)]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "has no dataset.json" in error
