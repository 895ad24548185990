"""The input files of ``run``, ``contacts`` and ``submit``: which flags go together (solver.io.inputs.INPUT_KINDS,
the API's table too) and the files they name."""
from pathlib import Path

from cli.sequences import sequence_flags_given
from solver.errors import InputError
from solver.io.inputs import FILE_FIELDS, InputFile, file_at, input_kind

# sequence flags that choose what of a skinned --source-animated file is read
ANIMATED_FLAGS = ("mesh", "animation")


def flag(field: str) -> str:
    """The command-line flag of an input field: ``source_rest`` -> ``--source-rest``."""
    return f"--{field.replace('_', '-')}"


def given_files(args, leave_out: tuple[str, ...] = ()) -> dict[str, Path]:
    """{field: path} of the input files the command line names, but those in ``leave_out``."""
    return {f: getattr(args, f) for f in FILE_FIELDS if getattr(args, f, None) is not None and f not in leave_out}


def args_input_kind(args, example: str | None, example_flag: str, leave_out: tuple[str, ...] = (),
                    from_job: bool = False) -> str:
    """solver.io.inputs.input_kind of the command line's files and sequence flags (``example``: the kind of the
    bundled example ``example_flag`` gives, or 'any'); InputError naming the flags otherwise."""
    for name in ANIMATED_FLAGS:
        if getattr(args, name, None) is not None and getattr(args, "source_animated", None) is None:
            raise InputError(flag(name), "only with --source-animated (a skinned file's characters and animations)")

    def spell(field: str) -> str:
        return example_flag if field == "example" else flag(field)
    options = sequence_flags_given(args) if hasattr(args, "no_filter") else []
    return input_kind(given_files(args, leave_out), example, options, from_job, spell, "command line",
                      f" (or give {example_flag})")


def input_files(args, leave_out: tuple[str, ...] = ()) -> dict[str, InputFile]:
    """The InputFile of every input file the command line names (InputError for one that does not exist)."""
    return {field: file_at(path) for field, path in given_files(args, leave_out).items()}
