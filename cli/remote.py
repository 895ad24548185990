"""Remote commands: ``submit``, ``status`` and ``download`` talk to the HTTP service (see docs/service.md).

The service URL and API key come from --url/--api-key or the environment
(SHAPE_TRANSFER_URL, SHAPE_TRANSFER_API_KEY). A refusal by the service exits
2 with its field and reason on one line; an unreachable service exits 1.
"""
import json
import os
import sys
import time
from pathlib import Path

import httpx

from cli.inputs import args_input_kind, input_files
from cli.sequences import add_sequence_arguments, sequence_flags_given, sequence_options
from solver.errors import InputError
from solver.limits import loads_json
from solver.io.sequences import sequence_format

FIELDS = ("source_rest", "source_pose", "target_rest", "segmentation")
RECONNECT_S = 2.0  # --wait: pause before following a job again after its events stream ended with a Redis outage


def register(sub) -> None:
    submit = sub.add_parser("submit", help="upload a transfer job to the service (optionally wait for its result)")
    for field in FIELDS:
        submit.add_argument(f"--{field.replace('_', '-')}", type=Path)
    submit.add_argument("--example", help="a bundled example on the server instead of the files: a case, or a pose "
                                          "sequence (a sequence job; the sequence flags apply)")
    submit.add_argument("--from-job", help="a finished one-pose job's id instead of files or an example: re-solve its "
                                           "inputs warm from its result, --options over its options")
    submit.add_argument("--preset", help="solver preset (default, paper)")
    submit.add_argument("--max-iters", type=int, help="iteration cap")
    submit.add_argument("--fit-tolerance", type=float, help="a target of another topology: the share of its "
                                                             "vertices the fitted template may miss "
                                                             "(fit_max_fraction)")
    submit.add_argument("--options", help="JSON object of further solver options")
    submit.add_argument("--wait", action="store_true", help="follow the job's progress (iterations; frames for a "
                                                            "sequence), then download the result (see --out)")
    submit.add_argument("--out", type=Path, help="where --wait saves the result, format from the extension: .glb, "
                                                 ".obj, .ply, .usdc (a sequence: .glb animated, .npz, .zip, .usdc); "
                                                 "default: <id>.glb")
    submit.add_argument("--quiet", action="store_true", help="no progress bar")
    add_sequence_arguments(submit)
    _common(submit)
    submit.set_defaults(func=cmd_submit)

    status = sub.add_parser("status", help="print a job's status as JSON")
    status.add_argument("id")
    _common(status)
    status.set_defaults(func=cmd_status)

    download = sub.add_parser("download", help="download a finished job's result mesh")
    download.add_argument("id")
    download.add_argument("--format", choices=["glb", "obj", "ply", "npz", "zip", "usdc"], default="glb",
                          help="obj, ply: one-pose jobs; npz, zip: sequence jobs; usdc: both")
    download.add_argument("--out", type=Path, help="output path (default: <id>.<format>)")
    _common(download)
    download.set_defaults(func=cmd_download)


def _common(parser) -> None:
    parser.add_argument("--url", default=os.environ.get("SHAPE_TRANSFER_URL", "http://127.0.0.1:8000"),
                        help="service base URL (env SHAPE_TRANSFER_URL)")
    parser.add_argument("--api-key", default=os.environ.get("SHAPE_TRANSFER_API_KEY"),
                        help="API key (env SHAPE_TRANSFER_API_KEY)")


def client(args) -> httpx.Client:
    headers = {"X-API-Key": args.api_key} if args.api_key else {}
    return httpx.Client(base_url=args.url, headers=headers, timeout=httpx.Timeout(60, read=None))


def checked(response: httpx.Response) -> httpx.Response:
    """The response if it succeeded; InputError (exit 2) with the service's field and reason otherwise."""
    if response.is_success:
        return response
    response.read()  # a streamed response (events, a result) has not read its body yet
    try:
        detail = response.json()["detail"]
        where = detail.get("field") or f"HTTP {response.status_code}"
        reason, file = detail["reason"], detail.get("file")
    except (ValueError, KeyError, TypeError, AttributeError):  # not the service's ErrorResponse
        raise InputError(f"HTTP {response.status_code}", response.text[:200]) from None
    if file and file not in reason:
        where = f"{where} ({file})"
    raise InputError(where, reason)


def _unreachable(args, exc: httpx.TransportError) -> SystemExit:
    return SystemExit(f"shape-transfer: error: cannot reach the service at {args.url} ({exc})")


def submission(args) -> tuple[dict, dict]:
    """(data, files) of the POST /v1/jobs form from the arguments: one pose (--source-pose), a pose sequence
    (--source-frames and the sequence flags, sent as the ``sequence`` field), a bundled --example, or a re-solve
    of an earlier job (--from-job)."""
    options = loads_json(args.options, "--options") if args.options else {}
    if not isinstance(options, dict):
        raise InputError("--options", "must be a JSON object")
    if args.preset:
        options["preset"] = args.preset
    if args.max_iters is not None:
        options["max_iterations"] = args.max_iters
    if args.fit_tolerance is not None:
        options["fit_max_fraction"] = args.fit_tolerance
    data = {"options": json.dumps(options)}
    # which flags go together: solver.io.inputs.INPUT_KINDS (the service tells an example's kind)
    kind = args_input_kind(args, "any" if args.example else None, "--example", from_job=bool(args.from_job))
    if kind == "from_job":
        return {**data, "from_job": args.from_job}, {}
    if sequence_flags_given(args):
        data["sequence"] = json.dumps(sequence_options(args).model_dump(mode="json", exclude_unset=True))
    if args.example:
        return {**data, "example": args.example}, {}
    if args.source_frames is not None:
        sequence_format(str(args.source_frames))  # refuse .txt before uploading
    return data, {field: (file.name, file.read_bytes()) for field, file in input_files(args).items()}


def follow(http: httpx.Client, job: dict, quiet: bool) -> dict:
    """Follow the job's Server-Sent Events with a progress bar (again after RECONNECT_S while the service answers
    that Redis is unavailable); the final status."""
    bar = None
    if not quiet and sys.stderr.isatty():
        from tqdm import tqdm
        if job.get("kind") == "sequence":  # counts frames (those the chunks solve, overlaps included)
            total, unit = (job.get("progress") or {}).get("frames"), "frame"
        else:
            cap = "restart_max_iterations" if job.get("from_job") else "max_iterations"  # jobstore.inputs.iteration_cap
            total, unit = job["options"].get(cap), "it"
        bar = tqdm(total=total, unit=unit, file=sys.stderr, leave=False)
    final = None
    try:
        while final is None:
            event, data = None, None
            with http.stream("GET", job["links"]["events"]) as r:
                checked(r)
                for line in r.iter_lines():
                    if line.startswith("event: "):
                        event = line[7:]
                    elif line.startswith("data: "):
                        data = json.loads(line[6:])
                        if event == "progress" and bar is not None:
                            bar.n = data["iteration"]
                            if (data.get("energies") or {}).get("total") is not None:
                                bar.set_postfix_str(f"E={data['energies']['total']:.3e}", refresh=False)
                            bar.refresh()
                        elif event == "done":
                            final = data
            if event == "error" and data.get("code") == "not_ready":  # Redis went away: the job may run on
                print(f"waiting: {data.get('reason')}", file=sys.stderr)
                time.sleep(RECONNECT_S)
            elif final is None:
                break
    finally:
        if bar is not None:
            bar.close()
    return final or checked(http.get(job["links"]["self"])).json()


def save(http: httpx.Client, job: dict, fmt: str, out: Path | None) -> Path:
    link = job["links"].get(f"result_{fmt}")
    if link is None:
        offered = [k.removeprefix("result_") for k, v in job["links"].items() if k.startswith("result_") and v]
        raise InputError("--format", f"a {job.get('kind', 'pose')} job's results are {', '.join(offered)}")
    out = out or Path(f"{job['id']}.{fmt}")
    with http.stream("GET", link) as r:
        checked(r)
        with open(out, "wb") as fh:
            for chunk in r.iter_bytes():
                fh.write(chunk)
    return out


def result_format(out: Path | None, links: dict) -> str:
    """The result format --out asks for by its extension if the job has that result (its ``links``), else glb:
    glb, obj, ply for one pose; glb (animated), npz, zip for a sequence."""
    ext = out.suffix.lower().lstrip(".") if out else ""
    return ext if ext and links.get(f"result_{ext}") else "glb"


def cmd_submit(args) -> int:
    data, files = submission(args)
    try:
        with client(args) as http:
            job = checked(http.post("/v1/jobs", data=data, files=files or None)).json()
            if not args.wait:
                print(job["id"])
                return 0
            final = follow(http, job, args.quiet)
            if final["status"] != "finished":
                print(f"shape-transfer: job {job['id']} {final['status']}: {final.get('error') or ''}".rstrip(": "),
                      file=sys.stderr)
                return 1
            out = save(http, final, result_format(args.out, final["links"]), args.out)
    except httpx.TransportError as exc:
        raise _unreachable(args, exc) from None
    frames = f"{final['frames']} frames at {final['fps']:g} fps, " if final.get("kind") == "sequence" else ""
    print(f"{out}: job {job['id']} finished, {frames}{final['iterations']} iterations, converged={final['converged']}")
    return 0


def cmd_status(args) -> int:
    try:
        with client(args) as http:
            print(json.dumps(checked(http.get(f"/v1/jobs/{args.id}")).json(), indent=1))
    except httpx.TransportError as exc:
        raise _unreachable(args, exc) from None
    return 0


def cmd_download(args) -> int:
    try:
        with client(args) as http:
            job = checked(http.get(f"/v1/jobs/{args.id}")).json()
            out = save(http, job, args.format, args.out)
    except httpx.TransportError as exc:
        raise _unreachable(args, exc) from None
    print(out)
    return 0
