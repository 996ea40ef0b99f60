"""The `tnr` command: demo, teach, repeat, run, sweep, train, eval, bench, record, experiment, robot, look. User errors print one line, no traceback."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import sim  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)
from nav.atomic import check_out_dir, check_out_file
from nav.errors import TnrError


def _demo(args: argparse.Namespace) -> int:
    from sim.closed_loop import RepeatConfig
    from sim.report import lap_table, print_table
    from sim.trial import TrialConfig, default_extractor, run_trial

    config = TrialConfig(scene=args.scene, variant=args.variant, repeat=RepeatConfig(laps=args.laps), seed=args.seed)
    check_out_dir(args.out)
    summary = run_trial(config, default_extractor(config), args.out, teach_map_path=args.map)
    print_table(lap_table(summary, f"SSM-Nav on {args.scene} ({args.variant}), bright, N = {config.nav.vpr.N}"))
    print(f"max lateral error averaged over {args.laps} laps: {summary['max_lateral_error_m_avg']:.3f} m "
          f"(SSM-Nav paper, bright: 0.066 m); success: {summary['success']}; "
          f"stage-I recall@1 {summary['stage1_recall_at_1']:.3f}; real-time factor {summary['real_time_factor']:.1f}; "
          f"wall {summary['total_wall_s']:.0f} s")
    print(f"wrote {Path(args.out) / 'summary.json'} and {Path(args.out) / 'trajectory.png'}")
    if args.cmd == "demo" and not args.lab_only:
        _demo_full_loop(Path(args.out), summary)
    return 0


def _demo_full_loop(out: Path, summary: dict) -> None:
    """The demo's second part: SSM-Nav on a shifted district stretch with the DSL diagnoser and the
    tuning agent beside it (sim.full_loop.DEMO); their sections go into summary.json."""
    from sim import full_loop
    from sim.report import print_table
    from sim.trial import write_json

    print("now all three systems: SSM-Nav repeats a shifted district stretch, the DSL diagnoser watches on the ORB VO, "
          "the tuning agent retunes it every window")
    result = full_loop.run(full_loop.DEMO)
    summary.update(full_loop.demo_sections(result))
    full_loop.figure(result, out / "full_loop.png", "make demo: SSM-Nav on district test-1 290-420 m (test domain), "
                                                     "the DSL diagnoser on the ORB VO, defaults vs agent-tuned")
    write_json(out / "summary.json", summary)
    print_table(full_loop.demo_table(result))
    print(f"added the 'diagnoser' and 'agent' sections to {out / 'summary.json'}; wrote {out / 'full_loop.png'}")


def _teach(args: argparse.Namespace) -> int:
    from sim.trial import TrialConfig, default_extractor, run_teach

    out = check_out_file(args.out)
    if out.exists() and not args.force:
        raise TnrError(f"{out} exists: pass --force to overwrite it, or choose another --out")
    config = TrialConfig(scene=args.scene, variant=args.variant)
    result = run_teach(config, default_extractor(config))
    result.teach_map.save(out)
    print(f"taught {len(result.teach_map)} keyframes over {result.teach_map.route_length:.1f} m -> {out}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from sim.report import lap_table, print_table
    from sim.scenario import load_scenario, save_scenario
    from sim.trial import default_extractor, run_trial

    config = load_scenario(args.scenario)
    out = check_out_dir(args.out or Path("results") / Path(args.scenario).stem)
    if (out / "summary.json").exists() and not args.force:
        raise TnrError(f"{out} holds the results of an earlier run: pass --force to overwrite them, or choose another --out")
    summary = run_trial(config, default_extractor(config), out, teach_map_path=args.map)
    save_scenario(config, out / "scenario.toml")
    print_table(lap_table(summary, f"{config.navigator} on {config.scene} ({config.variant}), {args.scenario}"))
    print(f"max lateral error averaged over {config.repeat.laps} laps: {summary['max_lateral_error_m_avg']:.3f} m; "
          f"completion {summary['completion']:.3f}; success: {summary['success']}; wall {summary['total_wall_s']:.0f} s")
    print(f"wrote {out / 'summary.json'}, {out / 'trajectory.png'} and the resolved {out / 'scenario.toml'}")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from sim.sweep import load_sweep, run_sweep

    sweep = load_sweep(args.sweep)
    out = check_out_dir(args.out or Path("results") / Path(args.sweep).stem)
    if sweep.duplicates:
        print(f"{sweep.duplicates} points of the sweep resolve to trials already in it: each runs once")
    try:
        result = run_sweep(sweep, out, backend=args.backend, workers=args.workers, address=args.address,
                           show_progress=not args.no_progress, retry_failed=args.retry_failed)
    except KeyboardInterrupt:
        print(f"interrupted: the finished trials are kept in {out / 'results.jsonl'}; rerun to resume", file=sys.stderr)
        return 130
    failed = result.failed
    print(f"{len(sweep.trials)} trials: {len(result.records) - len(failed)} ok, {len(failed)} failed "
          f"({result.resumed} finished earlier) -> {result.results_path}")
    for record in failed[:5]:
        print(f"  failed {record['trial_id']} {record['params']}: {record['error']}")
    return 1 if failed else 0


def _train(rest: list[str]) -> int:
    if rest[:1] == ["features"]:
        from sim.training_views import train_features

        return train_features(rest[1:])
    if rest[:1] == ["agent"]:
        from sim import agent_training

        return agent_training.main(rest[1:])
    from sim import dsl_training

    if rest[:1] == ["deepvo"]:
        return dsl_training.train_deepvo(rest[1:])
    return dsl_training.train_place_classifier(rest[1:])


def _record(args: argparse.Namespace) -> int:
    from sim import tuning_data
    for name in args.only or []:
        tuning_data.by_name(name)  # an unknown name fails before anything is recorded
    paths = tuning_data.record_all(Path(args.cache), args.only)
    for spec, path in zip([s for s in tuning_data.SEQUENCES if not args.only or s.name in args.only], paths):
        print(f"{spec.split:5s} {spec.name:20s} {spec.analogue:55s} {path}")
    return 0


def _eval(rest: list[str]) -> int:
    from sim.training_views import eval_features

    return eval_features(rest)


def _bench(rest: list[str]) -> int:
    from sim import bench

    return bench.main(rest)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog="tnr", description="tnr-testbed: visual teach and repeat in MuJoCo")
    sub = p.add_subparsers(dest="cmd", required=True)
    for name, help_ in (("demo", "teach the lab loop, repeat it, print a table, write summary and plot"),
                        ("repeat", "repeat a scene's route (teaching first unless --map is given)")):
        d = sub.add_parser(name, help=help_)
        d.add_argument("--scene", default="lab")
        d.add_argument("--variant", default="default")
        d.add_argument("--laps", type=int, default=3)
        d.add_argument("--seed", type=int, default=0)
        d.add_argument("--map", default=None, help="an existing teach map (.npz) to repeat")
        d.add_argument("--out", default=f"results/{name}")
        if name == "demo":
            d.add_argument("--lab-only", action="store_true",
                           help="skip the demo's second part (the district stretch with the diagnoser and the agent)")
    t = sub.add_parser("teach", help="teach a scene's route and save the teach map")
    t.add_argument("--scene", default="lab")
    t.add_argument("--variant", default="default")
    t.add_argument("--out", default="results/teach/teach_map.npz")
    t.add_argument("--force", action="store_true")
    r = sub.add_parser("run", help="run one scenario file: teach, repeat, metrics, artifacts")
    r.add_argument("scenario", help="a scenario TOML file (see sim/examples/)")
    r.add_argument("--out", default=None, help="results folder (default results/<scenario name>)")
    r.add_argument("--map", default=None, help="an existing teach map (.npz) to repeat instead of teaching")
    r.add_argument("--force", action="store_true", help="overwrite the results of an earlier run in --out")
    w = sub.add_parser("sweep", help="run a sweep file's trials in parallel; a rerun resumes")
    w.add_argument("sweep", help="a sweep TOML file (see sim/examples/)")
    w.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: processes on this machine; ray: Ray tasks (a local instance, or --address)")
    w.add_argument("--address", default=None, help="a Ray cluster's address (HOST:PORT, ray://HOST:PORT or auto)")
    w.add_argument("--workers", type=int, default=None, help="parallel trials (default: one per core)")
    w.add_argument("--out", default=None, help="results folder (default results/<sweep name>)")
    w.add_argument("--retry-failed", action="store_true", help="run the trials recorded as failed again")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub.add_parser("train", help="train networks: `tnr train features|deepvo|place-classifier|agent [...]`",
                   add_help=False)
    rec = sub.add_parser("record", help="record sequences: `tnr record tuning` (the tuning agent's 15 sequences)")
    rec.add_argument("what", choices=["tuning"])
    rec.add_argument("--only", nargs="*", default=None, help="names of sequences to record (default: all)")
    rec.add_argument("--cache", default="results/tuning/sequences")
    sub.add_parser("eval", help="evaluate networks: `tnr eval features [--weights FILE]`", add_help=False)
    sub.add_parser("bench", help="benchmarks: `tnr bench speed`", add_help=False)
    sub.add_parser("experiment", help="the papers' experiments: `tnr experiment NAME|all`", add_help=False)
    sub.add_parser("robot", help="check your own robot: `tnr robot check FILE.toml` ([robot] table)", add_help=False)
    sub.add_parser("look", help="a contact sheet of what the camera sees: `tnr look SCENARIO.toml`", add_help=False)
    if argv[:1] in (["train"], ["eval"], ["bench"], ["experiment"], ["robot"], ["look"]):
        cmd, rest = argv[0], argv[1:]
    else:
        cmd, rest = None, []
    try:
        if cmd == "train":
            if rest[:1] not in (["features"], ["deepvo"], ["place-classifier"], ["agent"]):
                p.error("usage: tnr train features|deepvo|place-classifier|agent [options]")
            return _train(rest)
        if cmd == "eval":
            if rest[:1] != ["features"]:
                p.error("usage: tnr eval features [--weights FILE] [--eval-rooms N]")
            return _eval(rest[1:])
        if cmd == "bench":
            return _bench(rest)
        if cmd == "robot":
            from sim import robot_check

            return robot_check.main(rest)
        if cmd == "look":
            from sim import look

            return look.main(rest)
        if cmd == "experiment":
            from sim import experiments

            return experiments.main(rest)
        args = p.parse_args(argv)
        if args.cmd in ("demo", "repeat"):
            return _demo(args)
        if args.cmd == "run":
            return _run(args)
        if args.cmd == "sweep":
            return _sweep(args)
        if args.cmd == "record":
            return _record(args)
        return _teach(args)
    except TnrError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2



if __name__ == "__main__":
    sys.exit(main())
