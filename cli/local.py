"""Local commands: ``run`` solves one transfer (or a pose sequence, --source-frames) on this machine, cold or
warm from an earlier result (--from-result). An .fbx in (--source-animated, --target-rest) or out (--out, a
skeletal result) goes through Blender (solver.io.fbx)."""
import json
import sys
from pathlib import Path

import numpy as np

from cli.inputs import args_input_kind, flag, input_files
from cli.sequences import add_sequence_arguments, json_file, sequence_options
from solver.errors import InputError
from solver.io.fbx import check_fbx_out, glb_to_fbx
from solver.io.inputs import InputFile, example_inputs, file_at, input_kind, read_file, read_inputs
from solver.io.meshes import WRITE_FORMATS, read_mesh, read_trimesh, write_bytes_atomic, write_mesh
from solver.io.transfer_inputs import TransferInputs
from solver.io.validate import check_mesh, check_same_template
from solver.options import PRESETS, TransferOptions, preset_options
from solver.registration.target import fit_target, output_frames, output_mesh
from solver.solve.transfer import transfer


def register(sub) -> None:
    run = sub.add_parser("run", help="transfer the target's shape onto the source pose")
    run.add_argument("--case", type=Path, help="a bundled example folder instead of the four inputs (a sequence "
                                                "folder, examples/sequences/<name>, runs the whole sequence)")
    run.add_argument("--source-rest", type=Path)
    run.add_argument("--source-pose", type=Path)
    run.add_argument("--target-rest", type=Path, help="the target's rest mesh: the source's template or a mesh of "
                                                       "its own (fitted first; with --case, instead of the case's); "
                                                       "a skinned .fbx is read through Blender")
    run.add_argument("--segmentation", type=Path)
    run.add_argument("--out", type=Path, required=True,
                     help="result mesh (.ply, .obj, .glb or .usdc); for a sequence .glb, .npz, .zip or .usdc, and "
                          ".fbx for one on the target's skeleton (written by Blender)")
    run.add_argument("--report", type=Path, help="write a JSON report here")
    run.add_argument("--preset", choices=sorted(PRESETS), default="default")
    run.add_argument("--up", choices=["x", "y", "z", "-x", "-y", "-z"])
    run.add_argument("--ground", help="auto, none or a height in the meshes' units")
    run.add_argument("--max-iters", type=int)
    run.add_argument("--fit-tolerance", type=float, help="a target of another topology: the share of its "
                                                          "vertices the fitted template may miss (the options' "
                                                          "fit_max_fraction, default 0.01)")
    run.add_argument("--options", type=Path, help="JSON file of further solver options")
    run.add_argument("--from-result", type=Path,
                     help="an earlier result of the same inputs (.glb, .ply, .obj) to re-solve from, warm (e.g. with "
                          "--options dropping a contact group); one pose only")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    add_sequence_arguments(run)
    run.set_defaults(func=cmd_run)


def inputs_from_args(args, target: bool = True) -> TransferInputs:
    """TransferInputs from --case (with --target-rest instead of its target) or the input files. Without
    ``target`` (listing the source pose's contacts needs no target) there is no --target-rest: source_rest stands
    in for it."""
    if args.case is not None:
        own = target and args.target_rest is not None  # the case's source on a target of one's own
        return example_inputs(args.case, read_file(file_at(args.target_rest), read_trimesh) if own else None)[0]
    leave_out = () if target else ("target_rest",)
    files = input_files(args, leave_out)
    if not target:
        files["target_rest"] = files.get("source_rest")
    input_kind([*files], spell=flag, where="command line", alternative=" (or give --case)")
    return read_inputs(files)[0]


def options_from_args(args, up: str | None = None) -> TransferOptions:
    """Options of --preset, then ``up`` (a bundled case's), the --options JSON file over them, then the flags
    given over it (--up, --ground, --max-iters, --fit-tolerance; a flag not given leaves the file's value)."""
    flags = {"up": args.up, "ground": args.ground, "max_iterations": getattr(args, "max_iters", None),
             "fit_max_fraction": getattr(args, "fit_tolerance", None)}
    return preset_options(args.preset, **{"up": up, **json_file(args.options),
                                          **{k: v for k, v in flags.items() if v is not None}})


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


def print_fit(target_fit) -> None:
    """One line of the fit error of a target of another topology (nothing for None)."""
    if target_fit is not None:
        e = target_fit.fit.error
        if e.get("seam_split"):
            print(f"target: the template's own mesh split along its UV seams ({e['target_vertices']} vertices), "
                  "solved as the template, no fit")
            return
        print(f"target fitted in {target_fit.fit.seconds:.1f} s: {e['target_vertices']} target vertices, mean "
              f"{e['mean']:.4g}, max {e['max']:.4g}, {e['fraction_beyond_threshold']:.1%} beyond {e['threshold']:.4g}")


def is_sequence_case(path: Path | None) -> bool:
    return path is not None and (path / "sequence.npz").exists()


def case_kind(path: Path | None) -> str | None:
    """The kind of the bundled example folder ``path`` (solver.io.inputs.example_inputs): 'sequence' or 'pose'."""
    return None if path is None else "sequence" if is_sequence_case(path) else "pose"


def cmd_run(args) -> int:
    # which flags go together: solver.io.inputs.INPUT_KINDS (--target-rest with --case: a target of one's own)
    kind = args_input_kind(args, case_kind(args.case), "--case", ("target_rest",) if args.case else ())
    if kind != "pose":
        if args.from_result is not None:
            raise InputError("--from-result", "re-solves one pose, not a sequence (--source-frames, "
                                              "--source-animated or a sequence --case): give --source-pose or a "
                                              "case folder")
        return cmd_run_sequence(args)
    if args.out.suffix.lower().lstrip(".") not in WRITE_FORMATS:
        raise InputError(str(args.out), f"output must end in one of {', '.join('.' + f for f in WRITE_FORMATS)}")
    options = options_from_args(args)
    inputs = inputs_from_args(args)
    if inputs.other_topology and args.from_result is not None:
        raise InputError("--from-result", "re-solves a target on the source's template; this target has a mesh "
                                          "of its own (solve it again without --from-result)")
    inputs, target_fit = fit_target(inputs, options)
    start = None if args.from_result is None else earlier_result(args.from_result, inputs)
    # a warm start runs under the solver's re-solve cap (solver.solve.transfer.transfer)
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
    print_fit(target_fit)
    print(f"{args.out}: {result.iterations} iterations, converged={result.converged}, "
          f"{result.seconds:.1f} s, contacts within t {result.contacts['pairs_within_t']}/{result.contacts['pairs']}, "
          f"vertices inside other parts {result.penetrations['vertices_inside_other_parts']}")
    return 0


def cmd_run_sequence(args) -> int:
    """``run --source-frames`` (or ``--source-animated``, or ``--case`` of a bundled sequence): retarget a pose
    sequence (solver.sequence.solve) and write it animated; a target of another topology is fitted once
    (solver.registration.target) and every frame carried onto its own mesh."""
    from solver.io.sequences import WRITE_SEQUENCE_FORMATS, load_sequence_case

    formats = (*WRITE_SEQUENCE_FORMATS, "fbx")
    if args.out.suffix.lower().lstrip(".") not in formats:
        raise InputError(str(args.out), "a sequence's output must end in one of "
                                        + ", ".join("." + f for f in formats))
    seq = sequence_options(args)
    read = None
    case = None if args.case is None else load_sequence_case(args.case)
    options = options_from_args(args, None if case is None else case.info.get("up"))
    if case is not None:  # the case's target, or --target-rest instead of it
        files = {} if args.target_rest is None else {"target_rest": file_at(args.target_rest)}
        target = read_file(files["target_rest"], read_trimesh) if files else None
        inputs, frames = example_inputs(args.case, target)
    else:
        files = input_files(args)
        inputs, frames = read_inputs(files, fps=seq.fps, mesh=seq.mesh, animation=seq.animation)
        if args.source_animated is not None:
            read = frames.read
            print_read(args.source_animated.name, read)
    inputs, target_fit = fit_target(inputs, options)
    print_fit(target_fit)
    run_sequence(args, files, inputs, target_fit, frames, options, seq, read)
    return 0


def print_read(name: str, read: dict) -> None:
    """One line of what was read of a skinned --source-animated file (solver.io.skinning), its warnings on
    stderr."""
    print(f"{name}: '{read['character']}', {len(read['meshes'])} mesh(es), {read['vertices']} vertices "
          f"({read['seam_copies_welded']} seam copies welded), {read['pieces']} piece(s), {read['joints']} joints, "
          f"parts from {read['parts_from']}, animation '{read['animation']}' ({read['frames']} frames)")
    for warning in read["warnings"]:
        print(f"shape-transfer: warning: {warning}", file=sys.stderr)


def run_sequence(args, files: dict[str, InputFile], inputs: TransferInputs, target_fit, frames, options, seq,
                 read: dict | None = None) -> None:
    """Retarget ``frames`` (solver.io.sequences's frames, fps) onto ``inputs``' target (the template fitted to it
    for a ``target_fit``, the frames then carried onto its own mesh; ``files``, the InputFiles read: the
    skinned ones give the rig); write --out and --report (with ``read``, what was read of a skinned source, as
    ``source_read``)."""
    from solver.solve.transfer import prepare_template
    from solver.rig.delivery import deliver, solve_holds
    from solver.sequence.solve import DEFAULT_FPS, retarget_sequence
    from solver.io.sequences import write_sequence

    rig = rig_target(args, files, seq, inputs, target_fit)  # before the solve: a result that cannot be fails now
    if args.out.suffix.lower() == ".fbx":
        if rig is None:
            raise InputError(str(args.out), "an .fbx result is animation of the target's skeleton: give a skinned "
                                            "--target-rest (or --rig-out skeletal with a skinned --source-animated)")
        check_fbx_out(str(args.out), float(seq.fps or frames.fps or DEFAULT_FPS))  # the rate the solve takes
    template = prepare_template(inputs.source_rest, inputs.target_rest, inputs.faces, inputs.segmentation, options)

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
    out_frames, out_faces, visual = output_frames(result.frames, inputs, target_fit)
    delivery = None if rig is None else deliver(
        rig.skinned, result.frames, out_frames, out_faces, None if target_fit is None else target_fit.fit.vertices,
        seq.corrective_tolerance, solve_holds(options, result.ground, inputs.target_rest))
    measured_frames = result.frames
    if delivery is None:
        write_sequence(args.out, out_frames, out_faces, result.fps, visual)
    else:  # what a viewer shows is what is measured
        write_delivery(args, rig, delivery, out_faces, result.fps, visual)
        measured_frames = delivery.template_frames
    report = {**result.report(), "target_fit": None if target_fit is None else target_fit.report(),
              "rig": None if delivery is None else delivery.skeletal.report()}
    if read is not None:
        report["source_read"] = read
    if args.report is not None:  # measured on the frames as delivered, as the service's report is
        from solver.sequence.metrics import contact_frames, frame_quality, summarise, temporal_quality
        from solver.sequence.solve import with_sequence_ground
        report["temporal"] = temporal_quality(frames.frames, measured_frames, result.pinned, options.up, result.raw)
        measured = [k for k in range(len(result.frames)) if seq.quality_every and k % seq.quality_every == 0]
        per_frame = frame_quality(inputs.source_rest, inputs.target_rest, inputs.faces,
                                  inputs.segmentation.to_json(), frames.frames, measured_frames,
                                  with_sequence_ground(options, result.ground), measured)
        report["quality"] = {"summary": summarise(per_frame), "per_frame": per_frame,
                             "contact_frames": contact_frames(per_frame)}
        write_bytes_atomic(args.report, json.dumps(report, indent=1, default=float).encode())
    per = report["seconds_per_frame"]
    print(f"{args.out}: {len(result.frames)} frames at {result.fps:g} fps, {result.seconds:.1f} s "
          f"(cold frame {per['cold_mean'] or 0:.1f} s, warm frame {per['warm_mean'] or 0:.1f} s), "
          f"filter {'off' if not seq.filter else f'{seq.cutoff_hz:g} Hz'}")
    if delivery is not None:
        rig = report["rig"]
        print(f"{args.out}: on the target's skeleton: {rig['joints']} joints keyed, {rig['correctives']} corrective "
              f"shape(s) on {rig['corrective_vertices']} vertices; skinned {rig['skeletal_mean_mm']:.2f} mm mean from "
              f"the solved frames, {rig['delivered_mean_mm']:.2f} mm with the correctives")


def rig_target(args, files: dict[str, InputFile], seq, inputs: TransferInputs, target_fit):
    """The solver.rig.delivery.RigTarget a sequence's result goes onto under its rig_out, or None (vertex
    animation): a skinned --target-rest's own skeleton, or for 'skeletal' a bare target rigged with the
    --source-animated skeleton, carried through the template's fit (``target_fit``; None: the target is the
    template's mesh); InputError where there is none. Read from ``files`` (an .fbx's converted GLB)."""
    from functools import partial
    from solver.rig.carried_rig import source_rig_carrier
    from solver.rig.delivery import target_rig
    if args.target_rest is None:
        if seq.rig_out == "skeletal":
            raise InputError("--rig-out", "'skeletal' puts the result on the target's own skeleton: give "
                                          "--target-rest, a skinned glTF/GLB or a mesh for the source's skeleton")
        return None
    carry = None
    if "source_animated" in files:
        source = files["source_animated"]
        carry = source_rig_carrier(source.read_bytes(), source.name, inputs, target_fit, seq.mesh)
    return read_file(files["target_rest"], partial(target_rig, rig_out=seq.rig_out, carry=carry), as_bytes=True)


def write_delivery(args, rig, delivery, faces, fps: float, visual) -> None:
    """--out of a skeletal delivery onto ``rig`` (solver.rig.delivery.RigTarget): a .glb is the rig's file with
    the clip on its joints, a .usdc the same as UsdSkel, an .fbx that GLB as Blender exports it, the other
    formats the delivered frames."""
    from solver.io.sequences import write_sequence
    from solver.rig.delivery import skeletal_file
    suffix = args.out.suffix.lower().lstrip(".")
    if suffix not in ("glb", "usdc", "fbx"):
        write_sequence(args.out, delivery.file_frames, faces, fps, visual)
        return
    data = skeletal_file("usdc" if suffix == "usdc" else "glb", rig.data, rig.name, delivery, fps, visual)
    write_bytes_atomic(args.out, glb_to_fbx(data, fps, str(args.out)) if suffix == "fbx" else data)
