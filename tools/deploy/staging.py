"""A directory replaced whole: the new tree is built beside it and swapped in by one rename.

`swarm deploy` never edits a deployment in place. It makes a private
directory next to DIR and fills it with hard links to DIR's files (nothing
is copied: a file the command does not change stays the very same file)
and with the files the command writes, each created anew (a link to the
old tree is unlinked, never written through). Then it exchanges the two
directories in one rename (Linux renameat2 with RENAME_EXCHANGE). Until
that rename DIR is the old deployment, untouched; from it on, the new one,
complete. A file the tool did not write is carried into the new tree as a
link at the same place, and is never removed.
"""

from __future__ import annotations

import ctypes
import errno
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path, PurePosixPath

# A deployment of the largest size holds ~5 files per process; far more entries
# than this is not a deployment, and walking them would be the whole cost.
MAX_ENTRIES = 200_000

_AT_FDCWD = -100
_RENAME_NOREPLACE, _RENAME_EXCHANGE = 1, 2


class DeployError(ValueError):
    """A deploy command that cannot be carried out; the message says why, in one line."""


def inspect(target: Path) -> bool:
    """Whether target exists. Refuses, before anything is touched, what must not be
    replaced: a symbolic link, something that is not a directory, a directory of
    another user's or in one, a path with no name of its own."""
    if not target.name or target.name in (".", ".."):
        raise DeployError(f"--out {target}: give a directory by its own name (e.g. /etc/swarm/keys)")
    try:
        above = os.stat(target.parent)
    except FileNotFoundError:
        above = None   # made by the command, as this user's
    except OSError as e:
        raise DeployError(f"{target.parent}: {e.strerror}") from None
    if above is not None and above.st_uid not in (0, os.geteuid()):
        raise DeployError(f"{target.parent} belongs to user {above.st_uid}, who could replace {target.name} in it "
                          f"while swarm deploy writes keys there: give a directory in one of this user's or "
                          f"root's")
    try:
        st = os.lstat(target)
    except FileNotFoundError:
        return False
    except OSError as e:
        raise DeployError(f"{target}: {e.strerror}") from None
    if stat.S_ISLNK(st.st_mode):
        raise DeployError(f"{target} is a symbolic link: give the directory itself")
    if not stat.S_ISDIR(st.st_mode):
        raise DeployError(f"{target} is not a directory")
    if st.st_uid != os.geteuid():
        raise DeployError(f"{target} belongs to user {st.st_uid}, not to this one ({os.geteuid()}): "
                          f"refusing to replace another user's files")
    return True


def tree(root: Path) -> tuple[list[str], list[str]]:
    """(directories, everything else) below root, as paths relative to it, each
    directory before what it holds; symbolic links are listed, not followed."""
    dirs: list[str] = []
    others: list[str] = []
    pending = [""]
    while pending:   # a loop, not recursion: a hostile tree may be nested arbitrarily deep
        rel = pending.pop()
        try:
            entries = list(os.scandir(root / rel if rel else root))
        except OSError as e:
            raise DeployError(f"{root / rel}: {e.strerror}") from None
        for entry in entries:
            child = f"{rel}/{entry.name}" if rel else entry.name
            if entry.is_dir(follow_symlinks=False):
                dirs.append(child)
                pending.append(child)
            else:
                others.append(child)
            if len(dirs) + len(others) > MAX_ENTRIES:
                raise DeployError(f"{root} holds more than {MAX_ENTRIES} entries: not a deployment")
    return dirs, others


def _identity(path: Path) -> tuple[int, int]:
    st = os.lstat(path)
    return st.st_dev, st.st_ino


def _parents(owned: set[str]) -> set[str]:
    return {str(p) for rel in owned for p in PurePosixPath(rel).parents if str(p) != "."}


def _check_owned(target: Path, owned: set[str], others: list[str]) -> None:
    """Each path the tool wrote must still be what it wrote: a regular file of this
    user's, below real directories (a link planted there would redirect a write)."""
    parents = _parents(owned)
    for rel in others:
        if rel in parents:
            raise DeployError(f"{target / rel} is not a directory, and swarm deploy keeps its files there: "
                              f"move it away first")
        if rel in owned:
            st = os.lstat(target / rel)
            if not stat.S_ISREG(st.st_mode):
                raise DeployError(f"{target / rel} is not a file swarm deploy wrote (a link or a special "
                                  f"file): move it away first")
            if st.st_uid != os.geteuid():
                raise DeployError(f"{target / rel} belongs to user {st.st_uid}, not to this one "
                                  f"({os.geteuid()}): refusing to replace it")


@contextmanager
def replacing(target: Path, owned: set[str], keep_owned: bool) -> Iterator[Path]:
    """A new tree for target, to fill in the block; it replaces target in one rename
    when the block ends without an error, and is discarded otherwise (target as it was).

    owned: the paths (relative to target) the tool itself wrote there. The new tree
    starts with a link to every other file of target's, and, if keep_owned, to the
    owned ones too. A file the tool did not write must still be in the new tree
    when the block ends; otherwise nothing is replaced."""
    existed = inspect(target)
    dirs, others = tree(target) if existed else ([], [])
    _check_owned(target, owned, others)
    foreign = {rel: _identity(target / rel) for rel in others if rel not in owned}
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        root = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    except OSError as e:
        raise DeployError(f"cannot build a new tree beside {target}: {e.strerror}") from None
    try:
        for rel in dirs:   # writable while it is filled, then each gets its mode back
            os.mkdir(root / rel, 0o700)
        for rel in others:
            if keep_owned or rel not in owned:
                os.link(target / rel, root / rel, follow_symlinks=False)
        for rel in dirs[::-1]:
            os.chmod(root / rel, stat.S_IMODE(os.lstat(target / rel).st_mode))
        yield root
        for rel, identity in foreign.items():
            if not os.path.lexists(root / rel) or _identity(root / rel) != identity:
                raise DeployError(f"{target / rel} was not written by swarm deploy, and the new deployment "
                                  f"writes that path: move it away first")
        tools = _parents(owned)
        for rel in dirs[::-1]:   # a directory the tool made and no longer uses goes with its files
            if rel in tools and os.path.isdir(root / rel) and not os.listdir(root / rel):
                os.rmdir(root / rel)
        old = _swap(root, target, existed)
    except OSError as e:
        shutil.rmtree(root, ignore_errors=True)
        where = str(e.filename).replace(str(root), str(target), 1) if e.filename else target   # as the user knows it
        raise DeployError(f"{where}: {e.strerror}; {target} is unchanged") from None
    except BaseException:
        shutil.rmtree(root, ignore_errors=True)
        raise
    if old is not None:
        _clear(old, target, owned)


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """renameat2(2); False where the system or the file system has no such call."""
    call = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if call is None:
        return False
    call.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    call.restype = ctypes.c_int
    if call(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL):
        return False
    raise OSError(code, os.strerror(code), str(dst))


def _swap(new: Path, target: Path, existed: bool) -> Path | None:
    """Put new in target's place; returns where the old tree now is (None if there was none)."""
    if not existed:
        if not _renameat2(new, target, _RENAME_NOREPLACE):
            os.rename(new, target)
        return None
    if _renameat2(new, target, _RENAME_EXCHANGE):
        return new
    # Without an atomic exchange, two renames: between them the old tree is whole under another name.
    aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
    os.rename(target, aside)
    try:
        os.rename(new, target)
    except OSError:
        os.rename(aside, target)
        raise
    return aside


def _clear(old: Path, target: Path, owned: set[str]) -> None:
    """Remove the replaced tree: the files the tool wrote, and the links to files that
    live on in target. Anything else (a file put in DIR while the command ran) stays."""
    try:
        dirs, others = tree(old)
    except DeployError:
        dirs, others = [], []
    for rel in others:
        try:
            if rel in owned or (os.path.lexists(target / rel) and _identity(target / rel) == _identity(old / rel)):
                os.unlink(old / rel)
        except OSError:
            pass
    for rel in ["", *dirs][::-1]:   # children before their parents
        try:
            os.rmdir(old / rel if rel else old)
        except OSError:
            pass
    if os.path.lexists(old):
        print(f"swarm deploy: warning: kept {old}: it holds files that swarm deploy did not write and that "
              f"are not in {target}", file=sys.stderr)
