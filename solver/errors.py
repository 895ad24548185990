"""The exception types of the solver: bad input names the file (or field) and the reason; a solve that diverged
names the iteration and the step."""


class InputError(ValueError):
    """Invalid user input. ``source`` names the file or field, ``reason`` says what is wrong."""

    def __init__(self, source: str, reason: str):
        self.source = source
        self.reason = reason
        super().__init__(f"{source}: {reason}")


class SolveError(InputError):
    """A solve whose iterates stopped being finite: ``iteration`` and ``step`` say where. An InputError, so that
    the command line prints it as one line and a job fails with it: the same input fails the same way."""

    def __init__(self, iteration: int, step: str, detail: str = "non-finite values"):
        self.iteration, self.step = iteration, step
        super().__init__("solve", f"diverged at iteration {iteration}: {step} gave {detail}; nothing was written")


def field_error(exc, prefix: str = "", flags: dict[str, str] | None = None, sep: str = ".",
                skip: tuple[str, ...] = ()) -> InputError:
    """The first error of a pydantic ValidationError ``exc`` as an InputError naming its field: ``prefix`` and the
    field joined by ``sep`` (``prefix`` alone for an error of the whole object), or the command-line flag that
    ``flags`` gives the field; ``skip``: the parts of a location that are not fields (FastAPI's 'body',
    'query')."""
    err = exc.errors()[0]
    field = ".".join(str(x) for x in err.get("loc", ()) if x not in skip)
    if flags and field in flags:
        return InputError(flags[field], err["msg"])
    return InputError(f"{prefix}{sep}{field}" if prefix and field else prefix or field, err.get("msg", "invalid value"))
