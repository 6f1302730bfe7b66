"""Which local ports are listened on, read from the kernel (/proc/net/tcp and tcp6), not by connecting."""

from __future__ import annotations

from pathlib import Path

LISTEN = "0A"  # the kernel's TCP_LISTEN state


def listeners(port: int) -> set[str]:
    """Local addresses listening on ``port`` (IPv4 dotted, IPv6 as the kernel's 32 hex digits)."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        path = Path(table)
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            addr, p = fields[1].split(":")
            if int(p, 16) == port and fields[3] == LISTEN:
                if len(addr) == 8:
                    out.add(".".join(str(int(addr[i : i + 2], 16)) for i in (6, 4, 2, 0)))
                else:
                    out.add(addr)
    return out
