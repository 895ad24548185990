"""Local commands: ``run`` solves one transfer (or a pose sequence, --source-frames) on this machine, cold or
warm from an earlier result (--from-result)."""
import json
import sys
from pathlib import Path

import numpy as np

from cli.sequences import add_sequence_arguments, json_file, sequence_flags_given, sequence_options
from solver.io.cases import case_inputs, load_case
from solver.errors import InputError
from solver.io.meshes import WRITE_FORMATS, read_mesh, read_trimesh, write_bytes_atomic, write_mesh
from solver.options import PRESETS, TransferOptions, preset_options
from solver.fit.target import fit_target, output_mesh
from solver.fit.transfer import TransferInputs, load_inputs, transfer
from solver.io.validate import check_mesh, check_same_template


def register(sub) -> None:
    run = sub.add_parser("run", help="transfer the target's shape onto the source pose")
    run.add_argument("--case", type=Path, help="a bundled example folder instead of the four inputs (a sequence "
                                                "folder, examples/sequences/<name>, runs the whole sequence)")
    run.add_argument("--source-rest", type=Path)
    run.add_argument("--source-pose", type=Path)
    run.add_argument("--target-rest", type=Path, help="the target's rest mesh: the source's template or a mesh of "
                                                       "its own (fitted first; with --case, instead of the case's)")
    run.add_argument("--segmentation", type=Path)
    run.add_argument("--out", type=Path, required=True,
                     help="result mesh (.ply, .obj, .glb or .usdc); for a sequence .glb, .npz, .zip or .usdc")
    run.add_argument("--report", type=Path, help="write a JSON report here")
    run.add_argument("--preset", choices=sorted(PRESETS), default="default")
    run.add_argument("--up", choices=["x", "y", "z", "-x", "-y", "-z"])
    run.add_argument("--ground", help="auto, none or a height in the meshes' units")
    run.add_argument("--max-iters", type=int)
    run.add_argument("--options", type=Path, help="JSON file of further solver options")
    run.add_argument("--from-result", type=Path,
                     help="an earlier result of the same inputs (.glb, .ply, .obj) to re-solve from, warm (e.g. with "
                          "--options dropping a contact group); one pose only")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    add_sequence_arguments(run)
    run.set_defaults(func=cmd_run)


def inputs_from_args(args, target: bool = True) -> TransferInputs:
    """TransferInputs from --case or the input files. Without ``target`` (listing the source pose's contacts
    needs no target) there is no --target-rest: source_rest stands in for it."""
    if args.case is not None:
        if target and args.target_rest is not None:  # the case's source on a target of one's own
            if not args.target_rest.exists():
                raise InputError(str(args.target_rest), "no such file")
            return case_inputs(load_case(args.case), read_trimesh(args.target_rest))
        return case_inputs(load_case(args.case))
    needed = ("source_rest", "source_pose", "target_rest", "segmentation") if target else \
        ("source_rest", "source_pose", "segmentation")
    missing = [f"--{k.replace('_', '-')}" for k in needed if getattr(args, k) is None]
    if missing:
        raise InputError("command line", f"missing {', '.join(missing)} (or give --case)")
    return load_inputs(args.source_rest, args.source_pose, args.target_rest if target else args.source_rest,
                       args.segmentation)


def options_from_args(args) -> TransferOptions:
    """Options of --preset, then the --options JSON file, then the flags over it (--up, --ground, --max-iters)."""
    return preset_options(args.preset, **{**json_file(args.options), "up": args.up, "ground": args.ground,
                                          "max_iterations": getattr(args, "max_iters", None)})


def earlier_result(path: Path, inputs: TransferInputs) -> np.ndarray:
    """(n, 3) vertices of --from-result, an earlier result of ``inputs`` (input units), checked to be one: a
    readable mesh with source_pose's vertex count and faces."""
    if not path.exists():
        raise InputError(str(path), "no such file")
    V, F = read_mesh(path)
    check_mesh(str(path), V, F)
    check_same_template({"source_pose": (inputs.source_pose, inputs.faces), str(path): (V, F)})
    return V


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


def is_sequence_case(path: Path | None) -> bool:
    return path is not None and (path / "sequence.npz").exists()


def cmd_run(args) -> int:
    if args.source_frames is not None or args.source_animated is not None or is_sequence_case(args.case):
        if args.from_result is not None:
            raise InputError("--from-result", "re-solves one pose, not a sequence (--source-frames, "
                                              "--source-animated or a sequence --case): give --source-pose or a "
                                              "case folder")
        return cmd_run_sequence(args)
    if sequence_flags_given(args):
        raise InputError(", ".join(sequence_flags_given(args)), "only with --source-frames, --source-animated (or "
                                                                "a sequence --case)")
    if args.out.suffix.lower().lstrip(".") not in WRITE_FORMATS:
        raise InputError(str(args.out), f"output must end in one of {', '.join('.' + f for f in WRITE_FORMATS)}")
    options = options_from_args(args)
    inputs = inputs_from_args(args)
    if inputs.other_topology and args.from_result is not None:
        raise InputError("--from-result", "re-solves a target on the source's template; this target has a mesh "
                                          "of its own (solve it again without --from-result)")
    inputs, target_fit = fit_target(inputs, options)
    start = None if args.from_result is None else earlier_result(args.from_result, inputs)
    # a warm start runs under the solver's re-solve cap (solver.fit.transfer.transfer)
    bar, update = _progress_bar(options.max_iterations if start is None else options.restart_max_iterations,
                                args.quiet)
    try:
        result = transfer(inputs, options, progress=update, start=start)
    finally:
        if bar is not None:
            bar.close()
    write_mesh(args.out, *output_mesh(result.vertices, inputs, target_fit))
    if args.report is not None:
        report = {**result.report(), "from_result": None if args.from_result is None else str(args.from_result),
                  "target_fit": None if target_fit is None else target_fit.report()}
        write_bytes_atomic(args.report, json.dumps(report, indent=1).encode())
    if target_fit is not None:
        e = target_fit.fit.error
        print(f"target fitted in {target_fit.fit.seconds:.1f} s: {e['target_vertices']} target vertices, mean "
              f"{e['mean']:.4g}, max {e['max']:.4g}, {e['fraction_beyond_threshold']:.1%} beyond {e['threshold']:.4g}")
    print(f"{args.out}: {result.iterations} iterations, converged={result.converged}, "
          f"{result.seconds:.1f} s, contacts within t {result.contacts['pairs_within_t']}/{result.contacts['pairs']}, "
          f"vertices inside other parts {result.penetrations['vertices_inside_other_parts']}")
    return 0


def cmd_run_sequence(args) -> int:
    """``run --source-frames`` (or ``--case`` of a bundled sequence): retarget a pose sequence
    (solver.sequence.solve) and write it animated."""
    from solver.segmentation import load_segmentation
    from solver.io.sequences import WRITE_SEQUENCE_FORMATS, FrameSequence, load_sequence_case
    from solver.fit.transfer import prepare_template

    if args.out.suffix.lower().lstrip(".") not in WRITE_SEQUENCE_FORMATS:
        raise InputError(str(args.out), "a sequence's output must end in one of "
                                        + ", ".join("." + f for f in WRITE_SEQUENCE_FORMATS))
    given = [flag for flag, value in (("--source-frames", args.source_frames), ("--source-animated",
                                                                                args.source_animated),
                                      ("--case", args.case), ("--source-pose", args.source_pose)) if value is not None]
    if len(given) > 1:
        raise InputError("command line", f"give one of --source-frames, --source-animated, --case, --source-pose, "
                                         f"not {' and '.join(given)}")
    if args.joint_parts is not None and args.source_animated is None:
        raise InputError("--joint-parts", "only with --source-animated (it groups a skin's joints into parts)")
    seq = sequence_options(args)
    case = None if args.case is None else load_sequence_case(args.case)
    up = args.up or (None if case is None else case.info.get("up"))
    options = preset_options(args.preset, **{**json_file(args.options), "up": up, "ground": args.ground,
                                             "max_iterations": args.max_iters})
    if case is not None:
        seg = load_segmentation(case.segmentation, len(case.source_rest), case.faces, source="segmentation.json")
        template = prepare_template(case.source_rest, case.target_rest, case.faces, seg, options)
        frames = FrameSequence(case.frames, case.fps, case.faces)
    elif args.source_animated is not None:
        template, frames = animated_files(args, options)
    else:
        template, frames = sequence_files(args, options)
    run_sequence(args, template, frames, options, seq)
    return 0


def sequence_files(args, options):
    """The template and the frames of ``run --source-frames`` from the input files."""
    from solver.segmentation import load_segmentation
    from solver.io.sequences import check_sequence_template, read_sequence
    from solver.fit.transfer import prepare_template
    from solver.io.validate import check_mesh, check_same_template

    missing = [f"--{k.replace('_', '-')}" for k in ("source_rest", "target_rest", "segmentation")
               if getattr(args, k) is None]
    if missing:
        raise InputError("command line", f"missing {', '.join(missing)} (or give --case)")
    meshes = {}
    for key in ("source_rest", "target_rest"):
        path = getattr(args, key)
        if not path.exists():
            raise InputError(str(path), "no such file")
        meshes[path.name if path.name not in meshes else key] = read_mesh(path)
    for name, (V, F) in meshes.items():
        check_mesh(name, V, F)
    check_same_template(meshes)
    (V_sr, F), (V_tr, _) = meshes.values()
    if not args.segmentation.exists():
        raise InputError(str(args.segmentation), "no such file")
    seg = load_segmentation(args.segmentation.read_bytes(), len(V_sr), F, source=args.segmentation.name)
    frames = read_sequence(args.source_frames)
    check_sequence_template(frames, len(V_sr), F, args.source_frames.name)
    return prepare_template(V_sr, V_tr, F, seg, options), frames


def animated_files(args, options):
    """The template and the frames of ``run --source-animated``: the skinned file's bind pose and skinned
    animation (solver.io.skinning), its segmentation (--segmentation, --joint-parts or the skin weights'), the
    target from --target-rest."""
    from solver.io.skinning import animated_source
    from solver.fit.transfer import prepare_template
    from solver.io.validate import check_mesh, check_same_template

    if args.source_rest is not None:
        raise InputError("--source-rest", "not with --source-animated: its bind pose is the source's rest")
    if args.target_rest is None:
        raise InputError("command line", "missing --target-rest")
    for path in (args.source_animated, args.target_rest, args.segmentation, args.joint_parts):
        if path is not None and not path.exists():
            raise InputError(str(path), "no such file")
    name = args.source_animated.name
    V_sr, F, seg, frames = animated_source(
        args.source_animated.read_bytes(), name, args.fps,
        None if args.segmentation is None else args.segmentation.read_bytes(),
        None if args.joint_parts is None else args.joint_parts.read_bytes(),
        segmentation_source=args.segmentation.name if args.segmentation else "segmentation",
        joint_parts_source=args.joint_parts.name if args.joint_parts else "joint_parts")
    V_tr, F_tr = read_mesh(args.target_rest)
    meshes = {name: (V_sr, F), args.target_rest.name if args.target_rest.name != name else "target_rest": (V_tr, F_tr)}
    for key, (V, faces) in meshes.items():
        check_mesh(key, V, faces)
    check_same_template(meshes)
    return prepare_template(V_sr, V_tr, F, seg, options), frames


def run_sequence(args, template, frames, options, seq) -> None:
    """Retarget ``frames`` (solver.io.sequences's frames, fps) on ``template``; write --out and --report."""
    from solver.sequence.solve import retarget_sequence
    from solver.io.sequences import write_sequence

    bar = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(total=len(frames.frames), unit="frame", file=sys.stderr, leave=False)

    def update(p):
        if bar is not None:
            bar.n = p.done
            bar.set_postfix_str(f"frame {p.frame} it {p.iteration}", refresh=False)
            bar.refresh()
    try:
        result = retarget_sequence(template, frames.frames, seq, fps=frames.fps, progress=update)
    finally:
        if bar is not None:
            bar.close()
    write_sequence(args.out, result.frames, result.faces, result.fps)
    report = result.report()
    if args.report is not None:
        from solver.sequence.metrics import temporal_quality
        report["temporal"] = temporal_quality(frames.frames, result.frames, result.pinned, options.up, result.raw)
        write_bytes_atomic(args.report, json.dumps(report, indent=1, default=float).encode())
    per = report["seconds_per_frame"]
    print(f"{args.out}: {len(result.frames)} frames at {result.fps:g} fps, {result.seconds:.1f} s "
          f"(cold frame {per['cold_mean'] or 0:.1f} s, warm frame {per['warm_mean'] or 0:.1f} s), "
          f"filter {'off' if not seq.filter else f'{seq.cutoff_hz:g} Hz'}")
