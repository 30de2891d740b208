"""Reading a reconstruction output folder back gives what was written."""

import numpy as np
import pytest

from analytic import sphere_acquisition
from napari_skinps.reconstruction.pipeline import reconstruct, write_reconstruction
from napari_skinps.io.results import ResultsError, read_reconstruction


def test_round_trip(tmp_path):
    acq = sphere_acquisition(shape=(48, 56), pixel_size_mm=0.1)
    rec = reconstruct(acq, channels=["red", "green"])
    out = write_reconstruction(rec, tmp_path / "out")
    saved = read_reconstruction(out)
    assert saved.channels == ("red", "green")
    assert saved.pixel_size_mm == pytest.approx(0.1)
    for ch in saved.channels:
        np.testing.assert_array_equal(saved.masks[ch], rec.results[ch].mask)
        np.testing.assert_allclose(saved.heights[ch], rec.results[ch].height, equal_nan=True)
        assert saved.normals(ch).shape == (48, 56, 3)
    assert read_reconstruction(out, channels=["green"]).channels == ("green",)


def test_errors_name_the_problem(tmp_path):
    with pytest.raises(ResultsError, match="not a folder"):
        read_reconstruction(tmp_path / "nope")
    with pytest.raises(ResultsError, match="no report.json"):
        read_reconstruction(tmp_path)
    rec = reconstruct(sphere_acquisition(shape=(32, 32)), channels=["red"])
    out = write_reconstruction(rec, tmp_path / "o")
    with pytest.raises(ResultsError, match="missing channel.*blue"):
        read_reconstruction(out, channels=["blue"])


def test_check_output_folder_protects_inputs_and_foreign_folders(tmp_path, monkeypatch):
    from napari_skinps.io.output import check_output_folder

    (tmp_path / "in.tif").write_text("raw")
    with pytest.raises(ValueError, match="would contain or replace the input"):
        check_output_folder(tmp_path, overwrite=True, inputs=[tmp_path / "in.tif"])
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="working, home or root"):
        check_output_folder(tmp_path, overwrite=True)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(FileExistsError, match="not empty"):
        check_output_folder(out, overwrite=False)
    with pytest.raises(FileExistsError, match=r"not a step output folder \(foreign\)"):
        check_output_folder(out, overwrite=True, not_ours=lambda d: "foreign", what="step")
    assert check_output_folder(out, overwrite=True, not_ours=lambda d: None) == out.resolve()
    assert (out / "keep.txt").read_text() == "x"  # the check never deletes anything


def test_move_into_place_never_loses_the_previous_output(tmp_path, monkeypatch):
    import os

    from napari_skinps.io.output import move_into_place

    out, new = tmp_path / "out", tmp_path / ".out.part"
    out.mkdir()
    (out / "old.txt").write_text("previous")
    decoy = tmp_path / ".out.old"          # a folder with the name a naive swap would use (and delete)
    decoy.mkdir()
    (decoy / "keep.txt").write_text("mine")
    new.mkdir()
    (new / "new.txt").write_text("new")
    real_replace = os.replace

    def failing(src, dst):
        if str(src) == str(new):
            raise OSError("disk full")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    monkeypatch.setattr(os, "rename", failing)
    with pytest.raises(OSError, match="disk full"):
        move_into_place(new, out, overwrite=True)
    assert (out / "old.txt").read_text() == "previous"     # moved back
    monkeypatch.setattr(os, "replace", real_replace)
    monkeypatch.setattr(os, "rename", real_replace)
    move_into_place(new, out, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"] and not new.exists()
    assert (decoy / "keep.txt").read_text() == "mine"       # untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.old", "out"]


def test_move_into_place_without_overwrite_replaces_only_nothing_or_an_empty_folder(tmp_path):
    from napari_skinps.errors import OutputExistsError
    from napari_skinps.io.output import move_into_place

    out, new = tmp_path / "out", tmp_path / ".out.part"
    out.mkdir()
    (out / "theirs.txt").write_text("theirs")
    new.mkdir()
    (new / "mine.txt").write_text("mine")
    with pytest.raises(FileExistsError, match=f"{out}.*non-empty folder") as info:  # old callers still catch it
        move_into_place(new, out)
    assert isinstance(info.value, OutputExistsError)
    assert sorted(p.name for p in out.iterdir()) == ["theirs.txt"] and (new / "mine.txt").is_file()
    (out / "theirs.txt").unlink()  # an empty folder (made by the user for us) is replaced
    move_into_place(new, out)
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"] and not new.exists()
    (tmp_path / "file").write_text("x")
    (tmp_path / "new2").mkdir()
    with pytest.raises(OutputExistsError, match="is a file"):
        move_into_place(tmp_path / "new2", tmp_path / "file")
    assert (tmp_path / "file").read_text() == "x"


def _appears_meanwhile(out, name):
    """Make ``out`` non-empty, as a concurrent run writing to the same -o would, while our work runs."""
    out.mkdir(exist_ok=True)
    (out / name).write_text(name)


def test_output_folder_never_replaces_a_folder_that_appeared_meanwhile(tmp_path):
    from napari_skinps.errors import OutputExistsError
    from napari_skinps.io.output import output_folder

    out = tmp_path / "out"
    with pytest.raises(OutputExistsError, match=str(out)):
        with output_folder(out) as tmp:
            (tmp / "result.txt").write_text("ours")
            _appears_meanwhile(out, "other_run.txt")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]             # our .part folder is gone
    assert sorted(p.name for p in out.iterdir()) == ["other_run.txt"]        # theirs is untouched


def test_output_folder_overwrite_replaces_only_our_previous_output(tmp_path):
    from napari_skinps.errors import OutputExistsError
    from napari_skinps.io.output import output_folder

    def not_ours(folder):
        return None if (folder / "report.json").is_file() else "no report.json"

    out = tmp_path / "out"
    with pytest.raises(OutputExistsError, match=rf"{out} is not a step output folder \(no report.json\)"):
        with output_folder(out, overwrite=True, not_ours=not_ours, what="step") as tmp:
            (tmp / "report.json").write_text("new")
            _appears_meanwhile(out, "foreign.txt")
    assert sorted(p.name for p in out.iterdir()) == ["foreign.txt"]
    (out / "foreign.txt").unlink()
    with output_folder(out, overwrite=True, not_ours=not_ours, what="step") as tmp:
        (tmp / "report.json").write_text("new")
        _appears_meanwhile(out, "report.json")                                 # a previous output of ours
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert (out / "report.json").read_text() == "new"


def test_move_into_place_checks_the_folder_it_actually_replaces(tmp_path):
    from napari_skinps.errors import OutputExistsError
    from napari_skinps.io.output import move_into_place

    out, new = tmp_path / "out", tmp_path / ".out.part"
    out.mkdir()
    (out / "foreign.txt").write_text("x")
    new.mkdir()
    with pytest.raises(OutputExistsError, match="not a napari-skinps output"):
        move_into_place(new, out, overwrite=True, not_ours=lambda d: "foreign")
    assert sorted(p.name for p in out.iterdir()) == ["foreign.txt"] and new.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.part", "out"]  # moved back, no .old left


def test_output_folder_gets_the_umask_permissions(tmp_path):
    import os
    import stat

    from napari_skinps.io.output import output_folder

    old = os.umask(0o022)
    try:
        with output_folder(tmp_path / "out") as tmp:
            assert stat.S_IMODE(tmp.stat().st_mode) == 0o755   # not mkdtemp's 0700
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o755
