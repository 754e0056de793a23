"""The ``railhunt`` command line: one sub-command per study.

Each sub-command lives in ``railhunt.analysis.commands.<name>`` and provides
``register(subparsers)`` (adding its parser and ``set_defaults(run=..., summary=...)``),
``run(args) -> dict`` (the results) and ``summary(result) -> str`` (human-readable text).

Exit status: 0 ok; 1 the analysis failed (a result with ``status == "failed"`` or a
non-zero ``exit_status``, or a file that cannot be written: its message on stderr); 2 bad
input (``InputError``: one line on stderr); 130 interrupted (Ctrl-C: one line saying what
was kept and how to continue -- a command may set ``args.interrupt_note``, a callable
returning that line).  Plausibility warnings are printed as one line each.
"""
from __future__ import annotations

import os

# The vehicle's dense problems are small (52x52 Jacobians, 158-unknown Hopf systems): OpenBLAS
# threads cost more than they give there (10 vehicle Hopf solves on 2 cores: 4.7 s threaded,
# 1.2 s single-threaded).  Must be set before numpy is first imported, hence before any
# railhunt import; setdefault so a user can still choose.  Sweep workers inherit it (dask's
# nanny also sets it for its worker processes).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

from railhunt.model.errors import InputError, PlausibilityWarning  # noqa: E402

__all__ = ["main", "build_parser"]

COMMANDS = ("contact", "export_c", "linear", "solve", "simulate", "bifurcation", "sweep", "reproduce", "params")


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available sub-command."""
    parser = argparse.ArgumentParser(prog="railhunt", description="Hunting stability of railway vehicles.")
    from importlib.metadata import PackageNotFoundError, version
    try:
        ver = version("railhunt")
    except PackageNotFoundError:
        ver = "unknown"
    parser.add_argument("--version", action="version", version=f"railhunt {ver}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"railhunt.analysis.commands.{name}")
        except ModuleNotFoundError as err:
            if err.name == f"railhunt.analysis.commands.{name}":
                continue  # command not available in this build
            raise
        module.register(sub)
    return parser




# a value that starts with '-' but is not a plain negative number: "-0.1,0.2" (argparse takes it for an option)
_NEGATIVE_LIST = re.compile(r"^-(\d|\.\d)[^=\s]*[,:][^=\s]*$")


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--opt -0.1,0.2`` -> ``--opt=-0.1,0.2`` so that argparse reads the list as the option's value."""
    out: list[str] = []
    for arg in argv:
        if out and _NEGATIVE_LIST.match(arg) and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def _interrupted_line(args: argparse.Namespace) -> str:
    note = getattr(args, "interrupt_note", None)
    if callable(note):
        return note()
    out = getattr(args, "out", None)
    if out and Path(out).is_dir() and any(Path(out).iterdir()):
        return f"interrupted; the files finished so far are in {out}"
    return "interrupted; nothing was written"


def _failure(result: object) -> str | None:
    """The message of a failed result (also of a failed case of a comparison), else None."""
    if not isinstance(result, dict):
        return None
    for case in [result, *result.get("cases", [])]:
        if isinstance(case, dict) and case.get("status") == "failed":
            return str(case.get("message") or "the analysis failed")
    return None


def _caused_by_interrupt(err: BaseException) -> bool:
    """Whether a KeyboardInterrupt is in the cause/context chain of ``err``."""
    seen = set()
    link: BaseException | None = err
    while link is not None and id(link) not in seen:
        if isinstance(link, KeyboardInterrupt):
            return True
        seen.add(id(link))
        link = link.__cause__ or link.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (see the module docstring)."""
    import matplotlib

    from railhunt.analysis.io import dump_json

    matplotlib.use("Agg")  # the one place that picks the backend: commands write plots to files, never a screen
    parser = build_parser()
    args = parser.parse_args(_join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    show_default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, PlausibilityWarning):
            print(f"railhunt {args.command}: warning: {message}", file=sys.stderr)
        else:
            show_default(message, category, filename, lineno, file, line)

    try:
        with warnings.catch_warnings():
            warnings.showwarning = show
            result = args.run(args)
    except InputError as err:
        print(f"railhunt {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"railhunt {args.command}: {_interrupted_line(args)}", file=sys.stderr)
        return 130
    except SystemError as err:
        # Ctrl-C inside a C extension (numpy's conversion of a CasADi result) surfaces as SystemError
        # "returned a result with an exception set", with the KeyboardInterrupt as its cause
        if not _caused_by_interrupt(err):
            raise
        print(f"railhunt {args.command}: {_interrupted_line(args)}", file=sys.stderr)
        return 130
    except OSError as err:  # a file that cannot be written or read back (full disk, permissions, removed)
        where = err.filename or (f"the results under --out {args.out}" if getattr(args, "out", None) else "a file")
        print(f"railhunt {args.command}: error: {where}: {err.strerror or err}", file=sys.stderr)
        return 1
    text = dump_json(result) if getattr(args, "json", False) else args.summary(result)
    try:
        print(text)
        sys.stdout.flush()
    except BrokenPipeError:  # e.g. piped into `head`: the reader left, not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    failure = _failure(result)
    if failure is not None:
        print(f"railhunt {args.command}: failed: {failure}", file=sys.stderr)
        return 1
    return int(result.get("exit_status", 0)) if isinstance(result, dict) else 0


if __name__ == "__main__":
    sys.exit(main())
