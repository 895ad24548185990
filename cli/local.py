"""Local commands: ``run`` solves one transfer on this machine."""
import json
import sys
from pathlib import Path

from solver.cases import case_inputs, load_case
from solver.errors import InputError
from solver.mesh_io import WRITE_FORMATS, write_bytes_atomic, write_mesh
from solver.options import PRESETS, preset_options
from solver.transfer import load_inputs, transfer


def register(sub) -> None:
    run = sub.add_parser("run", help="transfer the target's shape onto the source pose")
    run.add_argument("--case", type=Path, help="a bundled example folder instead of the four inputs")
    run.add_argument("--source-rest", type=Path)
    run.add_argument("--source-pose", type=Path)
    run.add_argument("--target-rest", type=Path)
    run.add_argument("--segmentation", type=Path)
    run.add_argument("--out", type=Path, required=True, help="result mesh (.ply, .obj or .glb)")
    run.add_argument("--report", type=Path, help="write a JSON report here")
    run.add_argument("--preset", choices=sorted(PRESETS), default="default")
    run.add_argument("--up", choices=["x", "y", "z", "-x", "-y", "-z"])
    run.add_argument("--ground", help="auto, none or a height in the meshes' units")
    run.add_argument("--max-iters", type=int)
    run.add_argument("--options", type=Path, help="JSON file of further solver options")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=cmd_run)


def inputs_from_args(args):
    """TransferInputs from --case or the four input files."""
    if args.case is not None:
        return case_inputs(load_case(args.case))
    missing = [f"--{k.replace('_', '-')}" for k in ("source_rest", "source_pose", "target_rest", "segmentation")
               if getattr(args, k) is None]
    if missing:
        raise InputError("command line", f"missing {', '.join(missing)} (or give --case)")
    return load_inputs(args.source_rest, args.source_pose, args.target_rest, args.segmentation)


def _progress_bar(total: int, quiet: bool):
    if quiet or not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm
    bar = tqdm(total=total, unit="it", file=sys.stderr, leave=False)

    def update(p):
        bar.n = p.iteration
        bar.set_postfix_str(f"E={p.energies['total']:.3e}", refresh=False)
        bar.refresh()
    return bar, update


def cmd_run(args) -> int:
    if args.out.suffix.lower().lstrip(".") not in WRITE_FORMATS:
        raise InputError(str(args.out), f"output must end in one of {', '.join('.' + f for f in WRITE_FORMATS)}")
    extra = {}
    if args.options is not None:
        try:
            extra = json.loads(args.options.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(str(args.options), f"not a JSON object of options ({exc})") from None
    options = preset_options(args.preset, **{**extra, "up": args.up, "ground": args.ground,
                                             "max_iterations": args.max_iters})
    inputs = inputs_from_args(args)
    bar, update = _progress_bar(options.max_iterations, args.quiet)
    try:
        result = transfer(inputs, options, progress=update)
    finally:
        if bar is not None:
            bar.close()
    write_mesh(args.out, result.vertices, result.faces)
    if args.report is not None:
        write_bytes_atomic(args.report, json.dumps(result.report(), indent=1).encode())
    print(f"{args.out}: {result.iterations} iterations, converged={result.converged}, "
          f"{result.seconds:.1f} s, contacts within t {result.contacts['pairs_within_t']}/{result.contacts['pairs']}, "
          f"vertices inside other parts {result.penetrations['vertices_inside_other_parts']}")
    return 0
