"""`follow-train`: train, resume, export and evaluate the learned local planner.

  follow-train train --config models/configs/shipped.toml [--runs runs] [--total-steps N]
  follow-train resume RUN_DIR [--total-steps N]
  follow-train export RUN_DIR/checkpoint.pt --out policy.onnx [--evaluation eval.json]
  follow-train evaluate --episodes 50 --seed 20000 [--planner policy|classical] [--model PATH]
                        [--compare classical]

`evaluate` prints {"passing": {...}, "crossing": {...}, "random": {...}} as JSON on its last line, each with
success_rate, avg_time_s (successful episodes), collisions (episodes ending in one), timeouts and episodes.
With `--compare classical` the policy and the dynamic-window planner run the same episodes (the same seeds)
and each scene holds both: {"passing": {"policy": {...}, "classical": {...}}, ...}.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

SHIPPED_MODEL = Path(__file__).resolve().parent / "shipped" / "policy.onnx"


def _train(args) -> int:
    from models import td3

    text = Path(args.config).read_text()
    cfg = td3.load_config(args.config)
    if args.total_steps:
        from msgs.config import replace_checked

        cfg = replace_checked(cfg, total_steps=args.total_steps)
    run = td3.new_run(cfg, text, Path(args.runs))
    print(f"run folder: {run.dir}", flush=True)
    run = td3.train(run)
    print(json.dumps({"run": str(run.dir), "steps": run.t, "wall_s": round(run.wall_s, 1),
                      "last_eval": run.last_eval}))
    return 0


def _resume(args) -> int:
    import dataclasses

    from models import td3

    run, ck = td3.load_run(Path(args.run_dir))
    if args.total_steps:
        run = dataclasses.replace(run, cfg=dataclasses.replace(run.cfg, total_steps=args.total_steps))
    print(f"resuming {run.dir} at step {run.t} of {run.cfg.total_steps}", flush=True)
    run = td3.train(run, ck)
    print(json.dumps({"run": str(run.dir), "steps": run.t, "wall_s": round(run.wall_s, 1),
                      "last_eval": run.last_eval}))
    return 0


def _export(args) -> int:
    import torch

    from models.export import export_onnx, git_commit
    from models.networks import Actor, NetworkConfig
    from msgs.config import from_mapping
    from onboard.observation import ObservationSpec

    ck = torch.load(args.checkpoint, weights_only=False)
    net = from_mapping(NetworkConfig, ck["config"]["network"])
    spec = ObservationSpec()
    actor = Actor(spec, net)
    actor.load_state_dict(ck["agent"]["actor"])
    evaluation = json.loads(Path(args.evaluation).read_text()) if args.evaluation else ck["last_eval"]
    commit = args.training_commit or ck.get("training_commit") or f"unknown (exported at {git_commit()})"
    meta = {"training_commit": commit, "seed": ck["config"]["seed"], "env_steps": ck["env_steps"],
            "train_steps": ck["t"], "train_wall_s": round(ck["wall_s"], 1), "evaluation": evaluation}
    out = export_onnx(actor, spec, args.out, meta)
    print(json.dumps({"out": str(out), "bytes": out.stat().st_size, "seed": meta["seed"],
                      "env_steps": meta["env_steps"]}))
    return 0


def _evaluate(args) -> int:
    from tqdm import tqdm

    from onboard.observation import ObservationSpec
    from sim_hil.local_eval import LOCAL_SCENES, ClassicalPlanner, OnnxPlanner, evaluate_local
    from sim_hil.scenarios import load_scenario

    if args.compare and args.planner != "policy":
        print("follow-train evaluate: --compare runs the policy beside the classical planner; "
              "leave --planner out", file=sys.stderr)
        return 2
    spec = ObservationSpec()
    names = ("policy", "classical") if args.compare else (args.planner,)
    results = {}
    total = sum(load_scenario(n).steps for n in LOCAL_SCENES)  # at most; all episodes of a scene run together
    for name in names:
        planner = ClassicalPlanner() if name == "classical" else OnnxPlanner(args.model, spec)
        with tqdm(total=total, desc=f"evaluate {name}", unit="step", file=sys.stderr) as bar:
            results[name] = evaluate_local(planner, args.episodes, args.seed, spec, progress=bar.update)
    if args.compare:
        print(json.dumps({scene: {name: results[name][scene] for name in names} for scene in LOCAL_SCENES}))
    else:
        print(json.dumps(results[args.planner]))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="follow-train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train from a TOML config into a new run folder")
    t.add_argument("--config", required=True)
    t.add_argument("--runs", default="runs", help="parent folder of the run folders")
    t.add_argument("--total-steps", type=int, default=0, help="override the config's total_steps")
    t.set_defaults(fn=_train)
    r = sub.add_parser("resume", help="continue a run from its last checkpoint")
    r.add_argument("run_dir")
    r.add_argument("--total-steps", type=int, default=0, help="train on to this many steps")
    r.set_defaults(fn=_resume)
    e = sub.add_parser("export", help="checkpoint -> ONNX with the observation spec and provenance")
    e.add_argument("checkpoint")
    e.add_argument("--out", required=True)
    e.add_argument("--evaluation", help="JSON file from `evaluate` to store in the metadata")
    e.add_argument("--training-commit", default="",
                   help="the commit the run trained on, for a run that did not record it (commit.txt)")
    e.set_defaults(fn=_export)
    v = sub.add_parser("evaluate", help="the local-planner scenes: passing, crossing, random")
    v.add_argument("--episodes", type=int, default=50)
    v.add_argument("--seed", type=int, default=20_000)
    v.add_argument("--planner", choices=("policy", "classical"), default="policy")
    v.add_argument("--model", default=str(SHIPPED_MODEL))
    v.add_argument("--compare", choices=("classical",),
                   help="also run the classical planner on the same episodes; both in the JSON")
    v.set_defaults(fn=_evaluate)
    return p


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s %(message)s")
    args = build_parser().parse_args(argv)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
