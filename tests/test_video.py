"""agents.evaluate RUN --record-video DIR: a video of every episode, the same scores."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from agents.evaluate import main as evaluate_main
from agents.runs import EvalProtocol, evaluate_run, make_run_config, train_run

HAVE_MOVIEPY = importlib.util.find_spec("moviepy") is not None
pytestmark = pytest.mark.skipif(not HAVE_MOVIEPY, reason="needs moviepy (the 'video' extra)")


def _run(root: Path, env: str) -> Path:
    config = make_run_config({"env": env, "total_steps": 1, "eval_episodes": 0,
                              "critic_hidden": [8], "actor_hidden": [8]})
    return train_run(config, root / "run", progress=False, tensorboard=False).run_dir


def _is_mp4(path: Path) -> bool:
    return path.stat().st_size > 1000 and path.read_bytes()[4:8] == b"ftyp"


def test_record_video_writes_every_episode_and_keeps_the_scores(tmp_path: Path) -> None:
    run = _run(tmp_path, "SmoothGym/DoubleIntegrator-v0")
    protocol = EvalProtocol(episodes=2, obs_noise=(0, 0.1), seed=7)
    plain = evaluate_run(run, protocol)
    videos = tmp_path / "videos"
    filmed = evaluate_run(run, protocol, record_video=videos)
    assert filmed.payload["results"] == plain.payload["results"]
    names = sorted(p.name for p in videos.glob("*.mp4"))
    assert names == [f"DoubleIntegrator-v0-noise-{level}-episode-{i}.mp4"
                     for level in ("0", "0.1") for i in (0, 1)]
    assert filmed.payload["videos"] == [str(videos / n) for n in names]
    assert all(_is_mp4(videos / n) for n in names)


def test_the_command_line_checks_the_folder_first(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path, "SmoothGym/VehicleSine-v0")
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit) as info:
        evaluate_main([str(run), "--record-video", str(blocker / "videos")])
    assert info.value.code == 2 and "--record-video" in capsys.readouterr().err
    assert evaluate_main([str(run), "--episodes", "1", "--env-kwargs",
                          '{"max_episode_steps": 30}', "--record-video",
                          str(tmp_path / "v")]) == 0
    assert "1 video(s) in" in capsys.readouterr().out
    assert _is_mp4(next((tmp_path / "v").glob("VehicleSine-v0-noise-train-0-episode-0.mp4")))


@pytest.mark.slow
@pytest.mark.parametrize(("env", "package"), [("SmoothGym/CartpoleSwingup-v0", "dm_control"),
                                              ("SmoothGym/Humanoid-v0", "mujoco")])
def test_record_video_of_the_mujoco_envs(tmp_path: Path, env: str, package: str) -> None:
    """DeepMind Control and Humanoid render headless (MUJOCO_GL=egl, set by the CI script)."""
    if importlib.util.find_spec(package) is None:
        pytest.skip(f"needs {package}")
    run = _run(tmp_path, env)
    result = evaluate_run(run, EvalProtocol(episodes=1, env_kwargs={"max_episode_steps": 20}),
                          record_video=tmp_path / "v")
    assert result.rows[0][1].lengths == [20]
    assert [Path(p).name for p in result.payload["videos"]] == \
        [f"{env.split('/')[-1]}-noise-train-0-episode-0.mp4"]
    assert _is_mp4(Path(result.payload["videos"][0]))
