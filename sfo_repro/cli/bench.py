"""``sfo-repro bench``: time the simulated experiments, optimised vs naive."""

from __future__ import annotations


from sfo_repro.cli import name_list, nonnegative_int, positive_int


def register(sub) -> None:
    from sfo_repro.environments import ENVIRONMENTS
    from sfo_repro.policies import POLICIES

    p = sub.add_parser(
        "bench",
        help="benchmark the simulator: trials/s per environment, optimised vs naive, scaling, memory",
        description=(
            "Time the simulated experiments in one run: trials per second per worker for each environment with "
            "the time split into heap generation, loading, settling, rendering, planning and outcome evaluation, "
            "for the optimised simulator and for a naive one (fixed-length settling after every pick, a fresh "
            "render every attempt, no caches), with their ratio; 1 vs 2 worker processes; resident memory over "
            "many trials in one worker; and the paired bootstrap. Figures are medians over --repeat runs."
        ),
    )
    p.add_argument("--json", action="store_true", help="print the full result as JSON on stdout instead of tables")
    p.add_argument("--trials", type=positive_int, default=3, metavar="N",
                   help="heaps per environment, mode and repeat; each heap is run by the 4 policies (default 3)")
    p.add_argument("--repeat", type=positive_int, default=3, metavar="K", help="repetitions; medians are reported (default 3)")
    p.add_argument("--envs", type=name_list("environment", tuple(ENVIRONMENTS)), default=("type", "placement", "both", "egad"), metavar="E[,E...]",
                   help="environments to time (default: Table II's type,placement,both,egad)")
    p.add_argument("--policies", type=name_list("policy", tuple(POLICIES)), default=("markov", "cluster", "circle", "swap"), metavar="P[,P...]",
                   help="policies run on every heap (default: Table II's markov,cluster,circle,swap)")
    p.add_argument("--physical", action="store_true", help="also time the 'physical' environment")
    p.add_argument("--scaling-trials", type=nonnegative_int, default=6, metavar="N",
                   help="heaps of the 1-vs-2-worker run (0 skips it; default 6)")
    p.add_argument("--memory-trials", type=nonnegative_int, default=40, metavar="M",
                   help="trials of the resident-memory run in one worker (0 skips it; default 40)")
    p.add_argument("--bootstrap-trials", type=nonnegative_int, default=8400, metavar="N",
                   help="synthetic paired trials of the bootstrap timing (0 skips it; default 8400)")
    p.add_argument("--bootstrap-resamples", type=positive_int, default=10_000, metavar="B",
                   help="bootstrap resamples (default 10000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="S", help="root seed (default 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from sfo_repro.bench import BenchSettings, format_report, run_bench

    envs = tuple(args.envs) + (("physical",) if args.physical and "physical" not in args.envs else ())
    settings = BenchSettings(envs=envs, policies=tuple(args.policies), trials=args.trials, repeat=args.repeat, scaling_trials=args.scaling_trials,
                             memory_trials=args.memory_trials, bootstrap_trials=args.bootstrap_trials,
                             bootstrap_resamples=args.bootstrap_resamples, seed=args.seed)
    result = run_bench(settings, progress=not args.no_progress)
    print(json.dumps(result, indent=1, sort_keys=True) if args.json else format_report(result))
    return 0
