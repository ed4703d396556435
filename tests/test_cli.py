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


def test_python_dash_m_morphlib_is_the_command():
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-m", "morphlib", "--version"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0 and result.stdout.startswith("morphlib ")


def test_lion_to_cat_landmarks_use_the_animals_own_sides():
    """The animals face +z with y up, so their own left is +x: every `left` landmark of the cat
    template lies at larger x than its `right` counterpart."""
    import json

    import numpy as np

    from tests.conftest import REPO, real_dataset

    cat = np.load(real_dataset("sumner_cat_poses"))["vertices"][0]
    pairs = json.loads((REPO / "config" / "landmarks" / "lion_to_cat.json").read_text())
    lefts = [k for k in pairs if "left" in k]
    assert len(lefts) == 5
    for name in lefts:
        assert cat[pairs[name][0], 0] > cat[pairs[name.replace("left", "right")][0], 0], name
