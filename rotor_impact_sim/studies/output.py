"""Writing analyze's files: whole or not at all, and never through a link.

Every file is written to a temporary file created safely (unpredictable name, O_EXCL) in the
directory it belongs to and then renamed onto its name. A rename replaces a symbolic link at
that name by the new file and leaves the link's target untouched, and a reader sees the old
file or the new one, never half of one.
"""

import contextlib
import os
from pathlib import Path
import tempfile
from typing import IO, Iterator


def _read_umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


# mkstemp creates files 0600; outputs get the mode open() would give them.
_FILE_MODE = 0o666 & ~_read_umask()


@contextlib.contextmanager
def replace_atomically(path: Path, mode: str = 'wb', **open_options) -> Iterator[IO]:
    """Open a temporary file beside path for writing; on success rename it to path.

    mode is 'wb' or 'w' (then open_options such as encoding apply). On an error the temporary
    file is removed and path is left as it was.
    """
    path = Path(path)
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.',
                                             suffix='.tmp')
    try:
        with os.fdopen(descriptor, mode, **open_options) as stream:
            yield stream
        os.chmod(temporary, _FILE_MODE)
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def prepare_directory(directory: Path, option: str = '--out') -> None:
    """Create directory (and parents) and prove it writable; ValueError naming option if not."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as error:
        raise ValueError(f'{option} {directory}: cannot write there: '
                         f'{error.strerror or error}') from None


def prepare_file(path: Path, option: str) -> None:
    """Create the folder of file path and prove it writable; ValueError naming option if not.

    For the files written after the work (a schedule, fitted parameters): a path that cannot
    take them (a folder at it, say) is refused before the work.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f'{option} {path}: is a directory; give the name of a file')
    prepare_directory(path.parent, option)
