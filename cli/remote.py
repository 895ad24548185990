"""Remote commands: ``submit``, ``status`` and ``download`` talk to the HTTP service (see docs/service.md).

The service URL and API key come from --url/--api-key or the environment
(SHAPE_TRANSFER_URL, SHAPE_TRANSFER_API_KEY). A refusal by the service exits
2 with its field and reason on one line; an unreachable service exits 1.
"""
import json
import os
import sys
from pathlib import Path

import httpx

from solver.errors import InputError

FIELDS = ("source_rest", "source_pose", "target_rest", "segmentation")


def register(sub) -> None:
    submit = sub.add_parser("submit", help="upload a transfer job to the service (optionally wait for its result)")
    for field in FIELDS:
        submit.add_argument(f"--{field.replace('_', '-')}", type=Path)
    submit.add_argument("--example", help="a bundled example case on the server instead of the four files")
    submit.add_argument("--preset", help="solver preset (default, paper)")
    submit.add_argument("--max-iters", type=int, help="iteration cap")
    submit.add_argument("--options", help="JSON object of further solver options")
    submit.add_argument("--wait", action="store_true", help="follow the job's progress, then download the GLB")
    submit.add_argument("--out", type=Path, help="where --wait saves the result (default: <id>.glb)")
    submit.add_argument("--quiet", action="store_true", help="no progress bar")
    _common(submit)
    submit.set_defaults(func=cmd_submit)

    status = sub.add_parser("status", help="print a job's status as JSON")
    status.add_argument("id")
    _common(status)
    status.set_defaults(func=cmd_status)

    download = sub.add_parser("download", help="download a finished job's result mesh")
    download.add_argument("id")
    download.add_argument("--format", choices=["glb", "obj", "ply"], default="glb")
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
    try:
        detail = response.json()["detail"]
        where = detail.get("field") or f"HTTP {response.status_code}"
        raise InputError(where, detail["reason"])
    except (ValueError, KeyError, TypeError):
        raise InputError(f"HTTP {response.status_code}", response.text[:200]) from None


def _unreachable(args, exc: httpx.TransportError) -> SystemExit:
    return SystemExit(f"shape-transfer: error: cannot reach the service at {args.url} ({exc})")


def submission(args) -> tuple[dict, dict]:
    """(data, files) of the POST /v1/jobs form from the arguments."""
    options = json.loads(args.options) if args.options else {}
    if not isinstance(options, dict):
        raise InputError("--options", "must be a JSON object")
    if args.preset:
        options["preset"] = args.preset
    if args.max_iters is not None:
        options["max_iterations"] = args.max_iters
    data = {"options": json.dumps(options)}
    if args.example:
        return {**data, "example": args.example}, {}
    missing = [f"--{f.replace('_', '-')}" for f in FIELDS if getattr(args, f) is None]
    if missing:
        raise InputError("command line", f"missing {', '.join(missing)} (or give --example)")
    files = {}
    for field in FIELDS:
        path = getattr(args, field)
        if not path.exists():
            raise InputError(str(path), "no such file")
        files[field] = (path.name, path.read_bytes())
    return data, files


def follow(http: httpx.Client, job: dict, quiet: bool) -> dict:
    """Follow the job's Server-Sent Events with a progress bar; the final status."""
    bar = None
    if not quiet and sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(total=job["options"].get("max_iterations"), unit="it", file=sys.stderr, leave=False)
    event, final = None, None
    try:
        with http.stream("GET", job["links"]["events"]) as r:
            checked(r)
            for line in r.iter_lines():
                if line.startswith("event: "):
                    event = line[7:]
                elif line.startswith("data: "):
                    data = json.loads(line[6:])
                    if event == "progress" and bar is not None:
                        bar.n = data["iteration"]
                        if data.get("energies"):
                            bar.set_postfix_str(f"E={data['energies']['total']:.3e}", refresh=False)
                        bar.refresh()
                    elif event == "done":
                        final = data
    finally:
        if bar is not None:
            bar.close()
    return final or checked(http.get(job["links"]["self"])).json()


def save(http: httpx.Client, job: dict, fmt: str, out: Path | None) -> Path:
    out = out or Path(f"{job['id']}.{fmt}")
    with http.stream("GET", job["links"][f"result_{fmt}"]) as r:
        checked(r)
        with open(out, "wb") as fh:
            for chunk in r.iter_bytes():
                fh.write(chunk)
    return out


def result_format(out: Path | None) -> str:
    """The result format --out asks for by its extension (glb by default)."""
    ext = out.suffix.lower().lstrip(".") if out else ""
    return ext if ext in ("glb", "obj", "ply") else "glb"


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
            out = save(http, final, result_format(args.out), args.out)
    except httpx.TransportError as exc:
        raise _unreachable(args, exc) from None
    print(f"{out}: job {job['id']} finished, {final['iterations']} iterations, converged={final['converged']}")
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
