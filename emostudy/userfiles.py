"""Files users hand the tools are hostile input: before one is read, it must be a regular
file (not a device, a FIFO or a folder; where asked, not a symbolic link) within a size
budget, and what is wrong is one error naming it (issue 47)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from emostudy.errors import InputError

__all__ = ["check_regular_file", "read_user_text", "check_yaml_aliases", "MAX_YAML_BYTES"]

MAX_YAML_BYTES = 4 * 1024 * 1024  # a protocol, a map file (ours are a few KB)


def check_regular_file(
    path: str | Path, what: str, max_bytes: int, error: type[InputError], links: bool = True
) -> int:
    """The size of ``path``, a regular file of at most ``max_bytes``; else ``error`` naming
    ``what``. With ``links=False`` a symbolic link is refused too (a file beside another
    that points elsewhere, e.g. at /etc/passwd)."""
    try:
        st = os.stat(path) if links else os.lstat(path)
    except FileNotFoundError:
        raise error(f"{what}: no such file") from None
    except (OSError, ValueError) as exc:
        raise error(f"{what}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    if stat.S_ISLNK(st.st_mode):
        raise error(f"{what}: is a symbolic link; give the file itself")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what}: not a regular file")
    if st.st_size > max_bytes:
        raise error(
            f"{what}: {st.st_size / 2**20:.0f} MB, more than the {max_bytes // 2**20} MB "
            "it may have"
        )
    return st.st_size


def read_user_text(path: str | Path, what: str, max_bytes: int, error: type[InputError]) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes`` (see
    :func:`check_regular_file`)."""
    check_regular_file(path, what, max_bytes, error)
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{what}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{what}: not UTF-8 text (byte {exc.start})") from None


def check_yaml_aliases(
    text: str, what: str, error: type[InputError], max_items: int = 10**6
) -> None:
    """Refuse YAML whose aliases expand it past ``max_items`` nodes: nested aliases make a
    few hundred bytes into billions of items for whatever walks them (a plain alias, as
    PyYAML's dump writes for a repeated object, is fine), and recursive ones never end."""
    import yaml

    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return  # the parser that reads it names the error, with its line
    sizes: dict[int, int] = {}
    stack = [(root, False)] if root is not None else []
    open_: set[int] = set()
    while stack:  # the expanded size of every node, shared nodes counted once each
        node, done = stack.pop()
        if id(node) in sizes:
            continue
        children = (
            [x for kv in node.value for x in (kv if isinstance(kv, tuple) else (kv,))]
            if isinstance(node.value, list)
            else []
        )
        if not done:
            if id(node) in open_:
                line = node.start_mark.line + 1
                raise error(f"{what}:{line}: a YAML alias refers to itself")
            open_.add(id(node))
            stack.append((node, True))
            stack.extend((c, False) for c in children if id(c) not in sizes)
            continue
        open_.discard(id(node))
        sizes[id(node)] = 1 + sum(sizes.get(id(c), 0) for c in children)
        if sizes[id(node)] > max_items:
            line = node.start_mark.line + 1
            raise error(
                f"{what}:{line}: its YAML aliases expand it to more than {max_items:,} items"
            )
