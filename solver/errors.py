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
