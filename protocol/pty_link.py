"""A stable name for a pseudo-terminal (``pty:/tmp/sdins-imu``, ``serial-pty:/tmp/imu``): a symlink to it,
owned by one process at a time.

The owner holds an exclusive ``flock`` on ``NAME.owner`` (its PID written in it) for as long as the name
is its own; the kernel lets the lock go when the process ends, however it ends (SIGKILL included), so a
name left by a dead emulator is taken over, and one held by a live one is refused
(:class:`PtyNameHeldError`, naming the holder's PID). The symlink is replaced atomically (a peer never
sees the name missing) and removed at :meth:`PtyLink.close` when it still points to the owner's pty.

>>> import os, tempfile
>>> d = tempfile.mkdtemp()
>>> a = PtyLink(os.path.join(d, "imu"), "/dev/pts/7")
>>> os.readlink(os.path.join(d, "imu"))
'/dev/pts/7'
>>> try:
...     PtyLink(os.path.join(d, "imu"), "/dev/pts/8")
... except PtyNameHeldError as e:
...     e.pid == os.getpid(), str(e).split(" (")[0].endswith(f"held by process {os.getpid()}")
(True, True)
>>> a.close(); os.path.exists(os.path.join(d, "imu"))
False
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tty


class PtyNameHeldError(ValueError):
    """The name is another live process's (:attr:`pid`)."""

    def __init__(self, link: str, pid: int | None) -> None:
        who = f"process {pid}" if pid is not None else "another process"
        super().__init__(
            f"pty name {link} is held by {who} (another sdins emulate?): give another name, or end that one"
        )
        self.pid = pid


class PtyLink:
    """The symlink ``link`` to the pty ``target``, owned by this process (module docstring).

    Parameters
    ----------
    link : str
        The name (a path; a directory there is refused).
    target : str
        The pty's path (``/dev/pts/N``).

    Raises
    ------
    PtyNameHeldError
        A live process owns the name.
    OSError
        The name cannot be made (a directory there, no such folder, no permission).
    """

    def __init__(self, link: str, target: str) -> None:
        if os.path.isdir(link) and not os.path.islink(link):
            raise IsADirectoryError(f"pty link {link} is a directory")
        self.link, self.target = link, target
        self._lock_path = f"{link}.owner"
        fd = self._lock()
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        tmp = f"{link}.{os.getpid()}.tmp"
        try:
            os.symlink(target, tmp)
            os.replace(tmp, link)  # atomic: a peer never sees the name missing
        except OSError:
            for undo in (lambda: os.unlink(tmp), self._release):
                try:
                    undo()
                except OSError:
                    pass
            raise

    def _lock(self) -> int:
        """The owner file, open and locked (a file its last owner removed as this one locked it: again)."""
        while True:
            fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = _pid_in(fd)
                os.close(fd)
                raise PtyNameHeldError(self.link, pid) from None
            try:
                same = os.stat(self._lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                return fd
            os.close(fd)

    def close(self) -> None:
        """The name given up: the symlink removed if it still points to our pty, the lock let go."""
        if self._fd < 0:
            return
        try:
            if os.readlink(self.link) == self.target:
                os.unlink(self.link)
        except OSError:
            pass
        self._release()

    def _release(self) -> None:
        if self._fd >= 0:
            try:
                os.unlink(self._lock_path)
            except OSError:
                pass
            os.close(self._fd)  # (the flock goes with it)
            self._fd = -1


def open_raw_pty(link: str | None) -> tuple[int, int, str, PtyLink | None]:
    """A pseudo-terminal in raw mode (no echo, no CR/LF translation before the peer sets its own): its
    master and slave descriptors, the slave's path, and, with ``link``, the stable name it holds
    (:class:`PtyLink`; both descriptors closed when the name cannot be taken, and the error raised)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    name = None
    if link is not None:
        try:
            name = PtyLink(link, path)
        except (OSError, ValueError):
            for fd in (master, slave):
                with contextlib.suppress(OSError):
                    os.close(fd)
            raise
    return master, slave, path, name


def _pid_in(fd: int) -> int | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        return int(os.read(fd, 32).decode().strip() or "x")
    except (OSError, ValueError):
        return None
