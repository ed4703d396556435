import subprocess
import sys

import numpy as np
import pytest

from morphlib.cli import main
from tests.conftest import DATASETS


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert "validate" in out and "info" in out


def test_validate_valid_database(tiny_database, capsys):
    assert main(["validate", str(tiny_database)]) == 0
    assert "valid (7 models" in capsys.readouterr().out


def test_validate_reports_broken_file(tmp_path, tiny_database, capsys):
    with np.load(tiny_database) as data:
        vertices, faces, names = data["vertices"].copy(), data["faces"], data["names"]
    vertices[2, 5] = np.nan
    broken = tmp_path / "broken.npz"
    np.savez(broken, vertices=vertices, faces=faces, names=names)
    assert main(["validate", str(broken)]) == 1
    err = capsys.readouterr().err
    assert "bend2: 1 vertices with NaN" in err and "INVALID" in err


def test_errors_are_one_line_with_exit_status_2(tmp_path):
    missing = tmp_path / "nofaces.npz"
    np.savez(missing, vertices=np.zeros((2, 3, 3)), names=np.array(["a", "b"]))
    result = subprocess.run([sys.executable, "-m", "morphlib.cli", "info", str(missing)],
                            capture_output=True, text=True)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "nofaces.npz: npz is missing array(s) faces" in lines[0]


def test_info_json(tiny_database, capsys):
    import json

    assert main(["info", str(tiny_database), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["models"] == 7 and info["vertices"] == 194


@pytest.mark.realdata
def test_validate_every_shared_dataset(capsys):
    paths = sorted(DATASETS.glob("*/*.npz"))
    if not paths:
        pytest.skip(f"no real datasets in {DATASETS}")
    for path in paths:
        assert main(["validate", str(path)]) == 0, path
    assert capsys.readouterr().out.count(": valid (") == len(paths)
