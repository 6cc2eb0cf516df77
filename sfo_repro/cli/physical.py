"""``sfo-repro physical``: add your own physical trials, get the template, list
what the analysis will read.

- ``add FILE [--name NAME]`` validates FILE (every problem at once, as
  ``FILE:LINE: column ...``, exit 1) and copies it into ``data/physical/``
  atomically, never replacing an existing file;
- ``template [--out PATH]`` writes the CSV template (never overwriting);
- ``list`` shows every CSV there, its trials and attempts, and whether the
  analysis reads it.

Then :data:`NEXT_COMMAND` (the README's) re-runs the analysis: Fig. 5, the
significance tests and the claims, without simulating (the simulated side
comes from the run cache or ``paper_figures/heap_results.parquet``).
"""

from __future__ import annotations

import sys

#: What to run after ``physical add``, exactly as the README's "Add your own trials" shows it.
NEXT_COMMAND = "sfo-repro reproduce --only physical --only significance --only claims"


def register(sub) -> None:
    p = sub.add_parser(
        "physical",
        help="add physical trial CSVs to data/physical/, write the template, list them",
        description=(
            "Manage the physical-trial logs analysed by the Fig. 5 and significance notebooks. "
            "'add' validates a CSV in the attempt-log format and copies it into data/physical/ "
            "(never overwriting); 'template' writes a template CSV; 'list' shows the files. "
            f"Afterwards run: {NEXT_COMMAND} (about a minute; nothing is simulated)"
        ),
    )
    p.add_argument("--dir", default=None, metavar="DIR",
                   help="the physical-trial folder (default: the repository's data/physical/)")
    actions = p.add_subparsers(dest="physical_action", metavar="ACTION", parser_class=type(p))

    a = actions.add_parser("add", help="validate a CSV and copy it into data/physical/",
                           description="Validate FILE against the attempt-log format (every problem is reported, "
                                       "as FILE:LINE: column ...; exit 1) and copy it into data/physical/ atomically. "
                                       "An existing file of the same name is never replaced.")
    a.add_argument("file", metavar="FILE", help="the CSV of attempts to add")
    a.add_argument("--name", default=None, metavar="NAME",
                   help="file name inside data/physical/ (default: FILE's name; '.csv' is appended if missing)")
    a.set_defaults(func=run_add)

    t = actions.add_parser("template", help="write the physical-trial CSV template",
                           description="Write the CSV template (required and physical columns, with example rows "
                                       "to replace). An existing file is never replaced.")
    t.add_argument("--out", default="physical_trials_template.csv", metavar="PATH",
                   help="where to write it (default: physical_trials_template.csv in the current folder)")
    t.set_defaults(func=run_template)

    ls = actions.add_parser("list", help="list the CSVs in data/physical/ and what the analysis reads",
                            description="List every CSV in data/physical/ with its trials and attempts, and whether "
                                        "the Fig. 5 / significance analysis reads it.")
    ls.set_defaults(func=run_list)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def _directory(args):
    from pathlib import Path

    from sfo_repro.paths import physical_dir

    return Path(args.dir) if args.dir else physical_dir()


def run_add(args) -> int:
    import os
    import shutil
    from pathlib import Path

    from sfo_repro.attempt_log import validate_files
    from sfo_repro.errors import LogFormatError, UserInputError

    src = Path(args.file)
    if not src.is_file():
        raise UserInputError(f"{src}: no such file")
    if src.suffix.lower() != ".csv":
        raise UserInputError(f"{src}: physical trials are added as .csv files")
    name = args.name or src.name
    if "/" in name or "\\" in name or name.startswith("."):
        raise UserInputError(f"--name must be a plain file name, got {name!r}")
    if not name.lower().endswith(".csv"):
        name += ".csv"
    problems = validate_files([src])
    if problems:
        raise LogFormatError(problems)
    directory = _directory(args)
    if directory.resolve() != src.parent.resolve():
        # its depth images (the learned columns) are read relative to the folder the copy will be in
        problems = validate_files([src], image_dir=directory)
        if problems:
            raise LogFormatError(problems + [
                f"{src}: its depth_image paths are relative to the CSV's folder and would not resolve from "
                f"{directory}: copy the images there first (keeping their relative paths), or write absolute paths"])
    directory.mkdir(parents=True, exist_ok=True)
    dest = directory / name
    if dest.exists():
        raise UserInputError(f"{dest} already exists; not overwriting it (choose another --name)")
    tmp = directory / f".{name}.{os.getpid()}.tmp"
    try:
        shutil.copyfile(src, tmp)
        try:
            os.link(tmp, dest)  # atomic and refuses an existing name, even one created meanwhile
        except FileExistsError:
            raise UserInputError(f"{dest} already exists; not overwriting it (choose another --name)") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    from sfo_repro.attempt_log import summarize_file

    n_trials, n_attempts = summarize_file(dest)
    print(f"added {dest} ({n_trials} trials, {n_attempts} attempts); now run: {NEXT_COMMAND}", file=sys.stderr)
    return 0


def run_template(args) -> int:
    from sfo_repro.attempt_log import write_template

    path = write_template(args.out)
    print(f"wrote {path}: fill in one row per grasp attempt, then: sfo-repro physical add {path}", file=sys.stderr)
    return 0


def run_list(args) -> int:
    from sfo_repro.attempt_log import summarize_file, validate_files
    from sfo_repro.errors import SfoReproError
    from sfo_repro.report.physical import EXAMPLE_NAME, TEMPLATE_NAME, physical_files

    directory = _directory(args)
    if not directory.is_dir():
        print(f"{directory}: no such directory", file=sys.stderr)
        return 0
    try:
        used = set(physical_files(directory).files)
    except SfoReproError:
        used = set()
    files = sorted(directory.glob("*.csv"))
    if not files:
        print(f"{directory}: no CSV files", file=sys.stderr)
    for f in files:
        if f.name.startswith("."):
            continue
        if f.name == TEMPLATE_NAME:
            print(f"{f.name}\ttemplate (not analysed)")
            continue
        problems = validate_files([f])
        if problems:
            print(f"{f.name}\tINVALID ({len(problems)} problem(s); run sfo-repro validate {f})")
            continue
        n_trials, n_attempts = summarize_file(f)
        kind = "SIMULATED example" if f.name == EXAMPLE_NAME else "trials"
        status = "analysed" if f in used else "not analysed (real trials present)"
        print(f"{f.name}\t{kind}: {n_trials} trials, {n_attempts} attempts\t{status}")
    return 0
