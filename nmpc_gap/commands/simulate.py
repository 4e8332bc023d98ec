"""``nmpc-gap simulate``: closed-loop episodes of the percentile MPC in the robot arena.

Runs :func:`nmpc_gap.envs.simulation.simulate` (episodes seeded from ``SeedSequence(--seed)``) in
``nmpc_gap/UnicycleGrid-v0``, prints success rate, collisions, mean steps to goal, per-step solve
time percentiles and the fallback count, and optionally writes the summary as JSON (``--json``)
and an animation of one episode (``--gif``). Registration imports nothing heavy: gymnasium and
matplotlib are imported when the command runs.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from typing import Any

from nmpc_gap.commands.checks import PROBLEMS


def _int_at_least(minimum: int):
    """argparse type: an integer >= ``minimum``, with an error naming the value."""
    what = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    return parse


_positive_int = _int_at_least(1)
_nonnegative_int = _int_at_least(0)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="closed-loop episodes of the percentile MPC in nmpc_gap/UnicycleGrid-v0",
        description="Run the percentile waypoint MPC in the paper's robot arena for N seeded "
        "episodes and report success rate, collisions (obstacle entries, agent collisions "
        "while a feasible waypoint existed, collisions during fallback steps), mean steps to "
        "goal, per-step solve-time percentiles and fallback steps. Episode i uses child i of "
        "numpy.random.SeedSequence(SEED) for the scene, the other robots and the sampling.",
    )
    p.add_argument("--episodes", type=_positive_int, default=200,
                   help="number of episodes (default: 200)")
    p.add_argument("--seed", type=_nonnegative_int, default=0, help="root seed (default: 0)")
    p.add_argument("--samples", type=_positive_int, default=None,
                   help="waypoints sampled per step, N_p (default: 300, or the certificate's)")
    p.add_argument("--certificate", type=pathlib.Path, default=None, metavar="PATH",
                   help="calibration certificate JSON to attach (configures the controller; a "
                   "certificate for another configuration is refused)")
    p.add_argument("--verify-key", type=pathlib.Path, default=None, metavar="FILE",
                   help="key that must verify the certificate's signature: an Ed25519 public "
                   "key (PEM, DER or OpenSSH) or the HMAC key file (an unsigned certificate "
                   "is refused)")
    p.add_argument("--require-signature", action="store_true",
                   help="refuse a certificate whose signature is not verified with "
                   "--verify-key (without it such a certificate is used with a warning: its "
                   "config sets the controller)")
    p.add_argument("--others", type=_nonnegative_int, default=None, metavar="M",
                   help="number of uncontrolled robots (default: the environment's, 1)")
    p.add_argument("--max-steps", type=_positive_int, default=None, metavar="K",
                   help="stop each episode after K steps (default: the environment's 1500)")
    p.add_argument("--json", type=pathlib.Path, default=None, metavar="PATH",
                   help="write the summary as JSON")
    p.add_argument("--per-episode", action="store_true",
                   help="include every episode's outcome in the JSON")
    p.add_argument("--gif", type=pathlib.Path, default=None, metavar="PATH",
                   help="write an animation of one episode (see --gif-episode)")
    p.add_argument("--gif-episode", type=_nonnegative_int, default=None, metavar="I",
                   help="episode index to animate, replayed with its own seed (default: the "
                   "longest successful episode, or the first failed one if none succeeded)")
    p.add_argument("--gif-every", type=_positive_int, default=3, metavar="K",
                   help="animate every K-th step (default: 3)")
    p.add_argument("--gif-max-frames", type=_positive_int, default=300, metavar="F",
                   help="at most F frames; K grows to fit (default: 300)")
    p.add_argument("--problem", choices=PROBLEMS, default=None,
                   help="the waypoint problem: 'line-of-sight' (default) or 'paper' (eq. NMPC-B "
                   "as published); with --certificate, the certificate's")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="do not show the progress bar")
    p.set_defaults(func=run)


def _trust(cert: Any, require: bool) -> None:
    """One warning line for a certificate without a verified signature; with
    ``--require-signature`` a refusal (:mod:`nmpc_gap.mpc.trust`)."""
    from nmpc_gap.mpc.trust import untrusted_reason

    reason = untrusted_reason(cert)
    if reason is None:
        return
    if require:
        raise ValueError(f"--require-signature: {reason}; refused (give --verify-key KEY)")
    print(f"nmpc-gap simulate: warning: {reason}; its config sets the controller (anyone can "
          "edit it and recompute its hashes): verify it with --verify-key, or refuse such "
          "files with --require-signature", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import warnings

    from nmpc_gap.arena.waypoint import MPCConfig
    from nmpc_gap.commands.checks import (
        EPISODE_BYTES,
        check_count_fits,
        check_samples_fit,
        input_file,
        key_arg,
        output_file,
        problem_line_of_sight,
    )
    from nmpc_gap.envs.simulation import (
        build_controller,
        episode_seeds,
        make_env,
        run_episode,
        simulate,
    )
    from nmpc_gap.mpc.trust import UntrustedCertificateWarning

    check_count_fits("--episodes", args.episodes, EPISODE_BYTES)
    if args.gif is None:
        for flag, value, default in (("--gif-episode", args.gif_episode, None),
                                     ("--gif-every", args.gif_every, 3),
                                     ("--gif-max-frames", args.gif_max_frames, 300)):
            if value != default:
                raise ValueError(f"{flag} needs --gif (no animation is written without it)")
    if args.gif is not None and args.gif_episode is not None and \
            args.gif_episode >= args.episodes:
        raise ValueError(f"--gif-episode must be < --episodes ({args.episodes}), got "
                         f"{args.gif_episode}")
    # paths and sizes are refused naming the argument before anything runs or is written
    if args.certificate is not None:
        input_file("--certificate", args.certificate)
    for flag, path in (("--json", args.json), ("--gif", args.gif)):
        if path is not None:
            output_file(flag, path)
    if args.samples is not None:
        check_samples_fit("--samples", args.samples, MPCConfig().horizon)
    if args.verify_key is not None and args.certificate is None:
        raise ValueError("--verify-key needs --certificate")
    if args.require_signature and args.certificate is None:
        raise ValueError("--require-signature needs --certificate")
    key = None if args.verify_key is None else key_arg("--verify-key", args.verify_key)
    env_kwargs = {} if args.others is None else {"n_others": args.others}
    config = None
    cert = args.certificate
    if cert is not None:
        from nmpc_gap.mpc.certificate import CalibrationCertificate

        # every check of nmpc_gap.mpc.certificate (recomputed fields, gaps.npz, digest, key)
        cert = CalibrationCertificate.from_json(args.certificate, verify_key=key)
        _trust(cert, args.require_signature)
    line_of_sight = problem_line_of_sight(args)
    if cert is not None and args.problem is not None and \
            MPCConfig.from_dict(cert.config["mpc"]).line_of_sight != line_of_sight:
        raise ValueError(f"--problem {args.problem} differs from the certificate's problem; "
                         "leave --problem out to use the certificate's")
    if args.samples is not None:
        if cert is not None:
            config = dataclasses.replace(MPCConfig.from_dict(cert.config["mpc"]),
                                         n_samples=args.samples)
        else:
            config = MPCConfig(n_samples=args.samples, line_of_sight=line_of_sight)
    elif cert is None and not line_of_sight:
        config = MPCConfig(line_of_sight=False)
    with warnings.catch_warnings():  # reported above as one line
        warnings.simplefilter("ignore", UntrustedCertificateWarning)
        mpc = build_controller(config, cert, env_kwargs, verify_key=key)
    summary = simulate(args.episodes, args.seed, mpc=mpc, env_kwargs=env_kwargs,
                       max_steps=args.max_steps, progress=args.progress)
    print(summary.format())
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary.to_dict(per_episode=args.per_episode),
                                        indent=2) + "\n")
        print(f"summary written to {args.json}")
    if args.gif is not None:
        from nmpc_gap.arena.animation import choose_episode, save_episode_gif

        gif_episode, why = ((args.gif_episode, "as asked by --gif-episode")
                            if args.gif_episode is not None else choose_episode(summary.results))
        print(f"animating episode {gif_episode}: {why}")

        env = make_env(mpc, **env_kwargs)
        try:
            seed = episode_seeds(args.seed, args.episodes)[gif_episode]
            result = run_episode(mpc, env, seed=seed, record=True, max_steps=args.max_steps,
                                 index=gif_episode)
        finally:
            env.close()
        frames = save_episode_gif(result, args.gif, every=args.gif_every,
                                  max_frames=args.gif_max_frames, seed=args.seed)
        print(f"animation of episode {gif_episode} ({result.steps} steps, "
              f"{result.termination}, {frames} frames) written to {args.gif}")
    sys.stdout.flush()
    return 0
