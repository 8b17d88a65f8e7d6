"""Command line: ``python -m smoothgym list`` prints the registered environments and their spaces.

``python -m smoothgym list --no-make`` lists ids and entry points only, without making the envs
(the paper setups need the ``dmc`` / ``mujoco`` extras to be made).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator, Sequence

import gymnasium as gym

import smoothgym

#: Loggers of third-party packages whose known notices at make time are not this listing's
#: business (dm_control's MJCF deprecation notices go to absl's logger).
QUIET_LOGGERS = ("absl",)


@contextlib.contextmanager
def _quiet_third_party() -> Iterator[None]:
    """Lower :data:`QUIET_LOGGERS` to errors while the envs are made."""
    loggers = [logging.getLogger(name) for name in QUIET_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _describe(env_id: str, make: bool) -> str:
    spec = gym.spec(env_id)
    steps = spec.max_episode_steps or "-"
    vector = "yes" if spec.vector_entry_point else "no"
    if not make:
        return f"{env_id:36s} steps={steps!s:5s} native-vector={vector:3s} {spec.entry_point}"
    try:
        env = gym.make(env_id)
    except Exception as exc:  # a missing optional extra: say so, keep listing
        return f"{env_id:36s} (cannot be made here: {exc})"
    text = (
        f"{env_id:36s} steps={steps!s:5s} native-vector={vector:3s}\n"
        f"    observation: {env.observation_space}\n    action:      {env.action_space}"
    )
    env.close()
    return text


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m smoothgym", description=__doc__.splitlines()[0]
    )
    sub = parser.add_subparsers(dest="command", required=True)
    list_cmd = sub.add_parser("list", help="print the registered SmoothGym environments")
    list_cmd.add_argument("--no-make", action="store_true", help="do not make the envs")
    args = parser.parse_args(argv)
    if args.command == "list":
        with _quiet_third_party():
            for env_id in smoothgym.registered_ids():
                print(_describe(env_id, make=not args.no_make))
    return 0


if __name__ == "__main__":
    sys.exit(main())
