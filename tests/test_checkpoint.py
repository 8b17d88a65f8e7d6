"""Integrity-checked checkpoints: corruption is detected, the previous checkpoint is kept."""

from __future__ import annotations

import os
import shutil
import warnings
import zipfile
from pathlib import Path

import pytest
import torch

from agents.runs import checkpoint as ck
from agents.runs.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    POLICY_FORMAT,
    POLICY_NAME,
    PREVIOUS_CHECKPOINT_NAME,
    IntegrityError,
    atomic_torch_save,
    load_checkpoint,
    load_file,
    save_checkpoint,
    verify_file,
)

ENV = "SmoothGym/DoubleIntegrator-v0"
TINY = ["--random-steps", "100", "--learning-starts", "100", "--buffer-size", "1000",
        "--actor-hidden", "8", "--critic-hidden", "8", "--no-progress", "--no-tensorboard",
        "--eval-episodes", "1"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real run with checkpoints at steps 100, 200 and the final one at 250."""
    from agents.train import main as train_main

    out = tmp_path_factory.mktemp("ckpt") / "run"
    assert train_main(["--env", ENV, "--actor", "mlp", "--total-steps", "250",
                       "--checkpoint-every", "100", "--out", str(out), *TINY]) == 0
    return out


def copy_run(run_dir: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(run_dir, dst)
    return dst


def tensor_record(path: Path) -> tuple[str, int, int]:
    """(name, data offset, size) of the largest tensor record of a PyTorch archive."""
    with zipfile.ZipFile(path) as archive:
        infos = [i for i in archive.infolist() if "/data/" in i.filename
                 and not i.filename.split("/", 1)[1].startswith(".data")]
        info = max(infos, key=lambda i: i.file_size)
        assert info.compress_type == zipfile.ZIP_STORED
    with path.open("rb") as f:  # local header: 30 bytes + name + extra
        f.seek(info.header_offset + 26)
        name_len = int.from_bytes(f.read(2), "little")
        extra_len = int.from_bytes(f.read(2), "little")
    return info.filename, info.header_offset + 30 + name_len + extra_len, info.file_size


def overwrite_64_bytes(path: Path) -> str:
    name, offset, size = tensor_record(path)
    assert size >= 64
    start = offset + (size - 64) // 2
    data = bytearray(path.read_bytes())
    data[start:start + 64] = bytes(b ^ 0xFF for b in data[start:start + 64])
    path.write_bytes(bytes(data))
    return name


def _step(data: dict) -> int:
    return int(data["agent"]["counters"]["global_step"])


def test_run_keeps_the_previous_checkpoint(run_dir: Path) -> None:
    current = load_file(run_dir / CHECKPOINT_NAME, CHECKPOINT_FORMAT)
    previous = load_file(run_dir / PREVIOUS_CHECKPOINT_NAME, CHECKPOINT_FORMAT)
    assert (_step(current), _step(previous)) == (250, 200)
    for name in (CHECKPOINT_NAME, PREVIOUS_CHECKPOINT_NAME, POLICY_NAME):
        assert len(verify_file(run_dir / name)) == 64  # a SHA-256 hex digest
    assert not list(run_dir.glob(".*.tmp"))


@pytest.mark.parametrize("name", [POLICY_NAME, CHECKPOINT_NAME])
def test_64_corrupted_bytes_in_a_tensor_record_are_detected(run_dir: Path, tmp_path: Path,
                                                           name: str) -> None:
    run = copy_run(run_dir, tmp_path)
    record = overwrite_64_bytes(run / name)
    # torch alone does not notice: it loads the damaged tensor
    torch.load(run / name, map_location="cpu", weights_only=False)
    fmt = POLICY_FORMAT if name == POLICY_NAME else CHECKPOINT_FORMAT
    with pytest.raises(IntegrityError, match="corrupt") as info:
        load_file(run / name, fmt)
    assert str(run / name) in str(info.value) and record in str(info.value)


def test_resume_falls_back_to_the_previous_checkpoint(run_dir: Path, tmp_path: Path) -> None:
    run = copy_run(run_dir, tmp_path)
    data, used = load_checkpoint(run)
    assert used == run / CHECKPOINT_NAME and _step(data) == 250
    overwrite_64_bytes(run / CHECKPOINT_NAME)
    with pytest.warns(UserWarning, match="previous checkpoint") as record:
        data, used = load_checkpoint(run)
    assert used == run / PREVIOUS_CHECKPOINT_NAME and _step(data) == 200
    message = str(record[0].message)
    assert CHECKPOINT_NAME in message and "corrupt" in message
    # a missing current checkpoint falls back too
    (run / CHECKPOINT_NAME).unlink()
    with pytest.warns(UserWarning, match="previous checkpoint"):
        assert load_checkpoint(run)[1] == used
    # both damaged: one error naming both
    overwrite_64_bytes(run / PREVIOUS_CHECKPOINT_NAME)
    with pytest.raises(ValueError, match="cannot be used either") as info:
        load_checkpoint(run)
    assert PREVIOUS_CHECKPOINT_NAME in str(info.value)


def test_evaluate_refuses_a_corrupted_policy(run_dir: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from agents.evaluate import main as evaluate_main

    run = copy_run(run_dir, tmp_path)
    overwrite_64_bytes(run / POLICY_NAME)
    with pytest.raises(SystemExit) as exc:
        evaluate_main([str(run), "--episodes", "1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "policy.pt" in err and "corrupt" in err and "Traceback" not in err


def test_a_corrupt_current_checkpoint_is_not_promoted(run_dir: Path, tmp_path: Path) -> None:
    run = copy_run(run_dir, tmp_path)
    good_previous = (run / PREVIOUS_CHECKPOINT_NAME).read_bytes()
    overwrite_64_bytes(run / CHECKPOINT_NAME)
    state = load_file(run / PREVIOUS_CHECKPOINT_NAME, CHECKPOINT_FORMAT)
    policy = {k: v for k, v in load_file(run / POLICY_NAME, POLICY_FORMAT).items()
              if k not in ("format", "version", "run")}
    with pytest.warns(UserWarning, match="not keeping it"):
        save_checkpoint(run, state["run"], state["agent"], state["logger"], policy)
    assert (run / PREVIOUS_CHECKPOINT_NAME).read_bytes() == good_previous
    verify_file(run / CHECKPOINT_NAME)


def test_damage_of_any_kind_is_named(tmp_path: Path) -> None:
    path = tmp_path / "x.pt"
    atomic_torch_save({"w": torch.arange(64.0)}, path)
    verify_file(path)
    assert torch.equal(torch.load(path, weights_only=True)["w"], torch.arange(64.0))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # truncated
    with pytest.raises(IntegrityError, match="corrupt"):
        verify_file(path)
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(IntegrityError, match=r"x\.pt"):
        verify_file(path)
    # a record rewritten with a matching CRC (zip-level repair) still fails the SHA-256
    atomic_torch_save({"w": torch.arange(64.0)}, path)
    with zipfile.ZipFile(path) as archive:
        items = [(i.filename, archive.read(i)) for i in archive.infolist()]
    rebuilt = tmp_path / "rebuilt.pt"
    with zipfile.ZipFile(rebuilt, "w", zipfile.ZIP_STORED) as archive:
        for name, blob in items:
            if name.endswith("/data/0"):
                blob = torch.zeros(64).numpy().tobytes()
            archive.writestr(name, blob)
    with pytest.raises(IntegrityError, match="SHA-256"):
        verify_file(rebuilt)


def test_files_without_integrity_record_are_crc_checked(tmp_path: Path) -> None:
    path = tmp_path / "legacy.pt"
    torch.save({"format": POLICY_FORMAT, "version": 1, "w": torch.arange(256.0)}, path)
    assert verify_file(path) is None
    assert torch.equal(load_file(path, POLICY_FORMAT)["w"], torch.arange(256.0))
    overwrite_64_bytes(path)
    with pytest.raises(IntegrityError, match="corrupt"):
        load_file(path, POLICY_FORMAT)


def test_a_copied_file_keeps_its_checksum(run_dir: Path, tmp_path: Path) -> None:
    shutil.copy(run_dir / POLICY_NAME, tmp_path / "copy.pt")
    assert verify_file(tmp_path / "copy.pt") == verify_file(run_dir / POLICY_NAME)


class Crash(BaseException):
    """What a kill looks like to the code after it: nothing after this point runs."""


@pytest.mark.parametrize("crash_at", range(12))
def test_a_crash_anywhere_in_save_checkpoint_leaves_a_good_checkpoint(
        run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, crash_at: int) -> None:
    """Stop save_checkpoint at its n-th file-system call: resume finds the old or the new."""
    run = copy_run(run_dir, tmp_path)
    state = load_file(run / CHECKPOINT_NAME, CHECKPOINT_FORMAT)
    policy = {k: v for k, v in load_file(run / POLICY_NAME, POLICY_FORMAT).items()
              if k not in ("format", "version", "run")}
    agent = dict(state["agent"])
    agent["counters"] = {**agent["counters"], "global_step": 300}
    calls = {"n": 0}

    def counted(fn):
        def wrapper(*args, **kwargs):
            calls["n"] += 1
            if calls["n"] > crash_at:
                raise Crash
            return fn(*args, **kwargs)
        return wrapper

    for name in ("replace", "link", "fsync", "unlink"):
        monkeypatch.setattr(ck.os, name, counted(getattr(os, name)))
    crashed = False
    try:
        save_checkpoint(run, state["run"], agent, state["logger"], policy)
    except Crash:
        crashed = True
    monkeypatch.undo()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data, _ = load_checkpoint(run)
    # checkpoint.pt is replaced in one rename: it is always the old or the new one, intact
    assert _step(data) in ((250, 300) if crashed else (300,))
    if crash_at == 0:
        assert crashed and _step(data) == 250
    if not crashed:
        assert calls["n"] <= crash_at
    verify_file(run / CHECKPOINT_NAME)


def test_cli_resume_continues_from_the_previous_good_checkpoint(run_dir: Path,
                                                                 tmp_path: Path) -> None:
    """`--resume` on a corrupt checkpoint.pt continues from the previous one, with a warning,
    and ends where the uninterrupted run ended (same final actor)."""
    from agents.train import main as train_main

    run = copy_run(run_dir, tmp_path)
    overwrite_64_bytes(run / CHECKPOINT_NAME)
    with pytest.warns(UserWarning, match="previous checkpoint"):
        assert train_main(["--resume", str(run), "--no-progress", "--no-tensorboard"]) == 0
    resumed, _ = load_checkpoint(run)
    original, _ = load_checkpoint(run_dir)
    assert _step(resumed) == _step(original) == 250
    for name, tensor in original["agent"]["actor"].items():
        assert torch.equal(resumed["agent"]["actor"][name], tensor), name


def test_swapped_equal_size_records_are_refused(run_dir: Path, tmp_path: Path) -> None:
    """Two equal-size tensor records renamed into each other's place (bytes, sizes and order
    unchanged, CRCs valid): torch.load would return the weights swapped; the digest covers
    the record names, so the file is refused."""
    src = run_dir / POLICY_NAME
    with zipfile.ZipFile(src) as archive:
        infos = [i for i in archive.infolist() if "/data/" in i.filename
                 and not i.filename.split("/", 1)[1].startswith(".data")]
        sizes: dict[int, list[str]] = {}
        for info in infos:
            sizes.setdefault(info.file_size, []).append(info.filename)
        a, b = next(names[:2] for names in sizes.values() if len(names) > 1)
        swapped = tmp_path / POLICY_NAME
        with zipfile.ZipFile(swapped, "w", zipfile.ZIP_STORED) as out:
            for info in archive.infolist():
                name = {a: b, b: a}.get(info.filename, info.filename)
                out.writestr(name, archive.read(info.filename))
    original = torch.load(src, weights_only=True)["actor"]
    damaged = torch.load(swapped, weights_only=True)["actor"]  # reads without complaint
    assert any(not torch.equal(original[k], damaged[k]) for k in original)
    with pytest.raises(IntegrityError, match="SHA-256 of its records"):
        verify_file(swapped)
