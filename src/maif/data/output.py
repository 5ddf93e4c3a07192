"""Output directories that never clobber an input and appear atomically.

Every maif writer of a data directory (``maif generate``, ``maif evaluate``,
:func:`maif.data.solutions.save_solutions`) goes through :func:`prepare_output_dir`, which
enforces one rule:

* the output may not be an input, lie inside one, or contain one (``ValueError`` naming both);
* an existing non-empty output is refused unless ``overwrite=True``;
* the writer fills a temporary sibling directory (``.NAME.tmp-*``, or ``.NAME.partial`` for a
  resumable writer) and :meth:`OutputDir.commit` renames it into place only when it is complete,
  so a reader sees the previous directory or the new one, never a mix. A writer that raises
  leaves no temporary directory behind; one killed outright leaves a clearly named hidden
  sibling that no loader reads (a resumable writer picks its ``.partial`` up again).

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> with tempfile.TemporaryDirectory() as root:
    ...     out = Path(root) / "set"
    ...     with prepare_output_dir(out) as staging:
    ...         _ = (staging.tmp / "a.txt").write_text("new")
    ...         _ = staging.commit()
    ...     sorted(p.name for p in Path(root).iterdir()), (out / "a.txt").read_text()
    (['set'], 'new')
"""

from __future__ import annotations

import logging
import os
import shutil
import uuid
from collections.abc import Iterable
from pathlib import Path

__all__ = ["OutputDir", "check_not_input", "check_output_dir", "fsync_dir", "prepare_output_dir"]

log = logging.getLogger(__name__)


def _resolved(p: str | Path) -> Path:
    return Path(p).expanduser().resolve()


def check_not_input(out: str | Path, inputs: Iterable[str | Path | None] = ()) -> None:
    """Raise ``ValueError`` if ``out`` is, lies inside, or contains one of ``inputs``.

    Example:
        >>> check_not_input("/data/sets/a/out", ["/data/sets/a"])  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: output directory '/data/sets/a/out' lies inside the input '/data/sets/a'; ...
    """
    o = _resolved(out)
    for inp in inputs:
        if inp is None:
            continue
        i = _resolved(inp)
        if o == i:
            rel = "is the input"
        elif o.is_relative_to(i):
            rel = "lies inside the input"
        elif i.is_relative_to(o):
            rel = "contains the input"
        else:
            continue
        raise ValueError(
            f"output directory {str(out)!r} {rel} {str(inp)!r}; writing there would destroy "
            "the input, choose another out"
        )


def fsync_dir(path: str | Path) -> None:
    """Flush a directory's entries (renames, new files) to disk; best effort where directories
    cannot be opened."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def _fsync_tree(root: Path) -> None:
    """Flush every file and directory below ``root`` to disk (best effort on odd systems)."""
    for dirpath, _, files in os.walk(root):
        for name in files:
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_dir(dirpath)


class OutputDir:
    """A staging directory that becomes ``final`` on :meth:`commit`.

    Made by :func:`prepare_output_dir`; use it as a context manager so that an exception
    removes the staging directory (a resumable one is kept, to be resumed).

    Attributes:
        final: where the output will appear.
        tmp: the staging directory to write into (a hidden sibling of ``final``).
        resumable: ``tmp`` is the stable ``.NAME.partial`` that a later run may continue.
        resumed: ``tmp`` already existed and holds a previous run's partial work.
    """

    def __init__(self, final: Path, tmp: Path, resumable: bool, resumed: bool) -> None:
        self.final = final
        self.tmp = tmp
        self.resumable = resumable
        self.resumed = resumed
        self.committed = False

    def commit(self) -> Path:
        """Replace ``final`` by the staging directory (files fsync'd, then renamed)."""
        if self.committed:
            raise ValueError(f"{str(self.final)!r} is already committed")
        _fsync_tree(self.tmp)
        old = None
        if self.final.exists() or self.final.is_symlink():
            old = self.final.parent / f".{self.final.name}.old-{uuid.uuid4().hex[:8]}"
            os.replace(self.final, old)
        os.replace(self.tmp, self.final)
        self.committed = True
        if old is not None:
            shutil.rmtree(old) if old.is_dir() and not old.is_symlink() else old.unlink()
        return self.final

    def abort(self) -> None:
        """Remove the staging directory (nothing is committed)."""
        if not self.committed and self.tmp.exists():
            shutil.rmtree(self.tmp)

    def __enter__(self) -> OutputDir:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and not self.resumable:
            self.abort()


def _recover_interrupted_commit(out: Path) -> None:
    """Undo a commit killed between its two renames; drop leftovers of a finished one."""
    olds = sorted(out.parent.glob(f".{out.name}.old-*")) if out.parent.is_dir() else []
    for old in olds:
        if not (out.exists() or out.is_symlink()):
            log.warning("restoring %s from an interrupted replacement (%s)", out, old.name)
            os.replace(old, out)
        elif old.is_dir():
            shutil.rmtree(old)
        else:
            old.unlink()


def check_output_dir(
    out: str | Path,
    inputs: Iterable[str | Path | None] = (),
    overwrite: bool = False,
    overwrite_hint: str = "overwrite=true",
) -> Path:
    """The checks of :func:`prepare_output_dir` alone (nothing is created): a writer that
    works long before it writes calls this first, to fail before the work.

    Example:
        >>> check_output_dir("/nonexistent/out").name
        'out'
    """
    check_not_input(out, inputs)
    final = Path(out).expanduser()
    _recover_interrupted_commit(final)
    if final.exists() and not final.is_dir():
        raise ValueError(f"output {str(out)!r} exists and is not a directory")
    if final.is_dir() and any(final.iterdir()) and not overwrite:
        raise ValueError(
            f"output directory {str(out)!r} is not empty; pass {overwrite_hint} to replace it "
            "(it is replaced only once the new output is complete)"
        )
    return final


def prepare_output_dir(
    out: str | Path,
    inputs: Iterable[str | Path | None] = (),
    overwrite: bool = False,
    resumable: bool = False,
    resume: bool = False,
    overwrite_hint: str = "overwrite=true",
) -> OutputDir:
    """Check an output directory against the rule above and create its staging directory.

    Args:
        out: the output directory (created on commit; its parent is created now).
        inputs: directories the writer reads (instance sets, ...); ``None`` entries are ignored.
        overwrite: allow replacing an existing non-empty ``out`` (and discarding a partial run).
        resumable: stage in the stable ``.NAME.partial`` sibling that a killed run leaves for
            a later ``resume``; otherwise in a fresh ``.NAME.tmp-*``.
        resume: continue the ``.NAME.partial`` left by a killed run (``resumable`` only).
        overwrite_hint: how the user passes ``overwrite`` (for error messages).

    Raises:
        ValueError: ``out`` is, lies inside, or contains an input; ``out`` is a file; ``out``
            is a non-empty directory and not ``overwrite``; a ``.partial`` exists and neither
            ``resume`` nor ``overwrite`` is given.
    """
    final = check_output_dir(out, inputs, overwrite, overwrite_hint)
    final.parent.mkdir(parents=True, exist_ok=True)
    if not resumable:
        tmp = final.parent / f".{final.name}.tmp-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
        return OutputDir(final, tmp, resumable=False, resumed=False)
    tmp = final.parent / f".{final.name}.partial"
    resumed = False
    if tmp.exists():
        if resume:
            resumed = True
        elif overwrite:
            shutil.rmtree(tmp)
        else:
            raise ValueError(
                f"{str(tmp)!r} holds an unfinished run writing {str(out)!r}; pass resume=true to "
                f"continue it or {overwrite_hint} to discard it"
            )
    tmp.mkdir(exist_ok=True)
    return OutputDir(final, tmp, resumable=True, resumed=resumed)
