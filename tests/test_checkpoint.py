import pytest
import torch

from visrep import checkpoint


def test_keeps_the_last_two_and_ignores_partial_files(tmp_path):
    for frame in (10, 20, 30):
        checkpoint.save(tmp_path, frame, {"w": torch.tensor([float(frame)])}, keep=2)
    (checkpoint.checkpoint_dir(tmp_path) / "step_0000000040.pt.tmp").write_bytes(b"half written")
    names = [p.name for p in checkpoint.list_checkpoints(tmp_path)]
    assert names == ["step_0000000020.pt", "step_0000000030.pt"]
    assert checkpoint.load(tmp_path)["w"].item() == 30.0


def test_corrupt_checkpoint_is_a_clear_error_and_the_previous_survives(tmp_path):
    checkpoint.save(tmp_path, 10, {"w": torch.ones(1)})
    bad = checkpoint.checkpoint_dir(tmp_path) / "step_0000000020.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(checkpoint.CheckpointError, match="cannot load checkpoint"):
        checkpoint.load(bad)
    assert checkpoint.load(checkpoint.list_checkpoints(tmp_path)[0])["w"].item() == 1.0


class Evil:
    pass


def test_pickled_objects_are_refused(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"x": Evil()}, path)
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.load(path)


def test_empty_run_dir_says_so(tmp_path):
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        checkpoint.load(tmp_path)
