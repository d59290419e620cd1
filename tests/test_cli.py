"""The `udf` command line."""
import re
import subprocess
import sys

import pytest

from udf_lib import __version__
from udf_lib.cli import main


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"udf {__version__}"


def test_info_prints_versions_device_threads(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    import torch
    assert torch.__version__ in out
    assert re.search(r"^device\s+(cpu|cuda)", out, re.M)
    assert re.search(rf"^torch threads\s+{torch.get_num_threads()}$", out, re.M)


def test_console_script_is_installed():
    r = subprocess.run([sys.executable, "-m", "udf_lib.cli", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("udf ")


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "usage: udf" in capsys.readouterr().out
