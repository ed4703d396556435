import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DATASETS = Path(os.environ.get("MORPHLIB_DATASETS", REPO.parent / "shared" / "datasets"))


def real_dataset(name):
    """Path of ``../shared/datasets/<name>/<name>.npz``, or skip the test with the reason."""
    path = DATASETS / name / f"{name}.npz"
    if not path.is_file():
        pytest.skip(f"real dataset {name} not available ({path} missing)")
    return path


@pytest.fixture
def tiny_database(tmp_path):
    """A seven-model bent-cylinder database written as .npz; returns its path."""
    from morphlib.synthetic import bent_cylinder_database

    vertices, faces = bent_cylinder_database()
    path = tmp_path / "tiny.npz"
    np.savez(path, vertices=vertices, faces=faces, names=np.array([f"bend{i}" for i in range(len(vertices))]))
    return path
