"""Folders of real CommonRoad files for the eval tests (symlinks into the data folder)."""

import pytest


@pytest.fixture(scope="module")
def xml_folder(tmp_path_factory, data_dir):
    """`xml_folder(names)`: a fresh folder holding links to those files of the data folder."""
    def make(names):
        src = tmp_path_factory.mktemp("xml")
        for name in names:
            (src / name).symlink_to(data_dir / name)
        return src

    return make
