"""The ELF kernel inside a compressed ``vmlinuz`` (Debian's is xz; gzip too), written out for qemu's
``-kernel`` (an ELF vmlinux boots through its PVH entry: no firmware and no decompressor in the guest).

usage: python3 extract_vmlinux.py VMLINUZ OUT
"""

import lzma
import sys
import zlib
from pathlib import Path

ELF = b"\x7fELF"
# each compressed stream's magic and a decompressor for it
FORMATS = ((b"\xfd7zXZ\x00", lambda: lzma.LZMADecompressor()), (b"\x1f\x8b\x08", lambda: zlib.decompressobj(31)))


def extract(vmlinuz: bytes) -> bytes:
    """The first compressed stream of ``vmlinuz`` that decompresses to an ELF file."""
    for magic, decompressor in FORMATS:
        i = vmlinuz.find(magic)
        while i >= 0:
            try:
                out = decompressor().decompress(vmlinuz[i:])
            except (lzma.LZMAError, zlib.error, EOFError):
                out = b""
            if out[:4] == ELF:
                return out
            i = vmlinuz.find(magic, i + 1)
    raise ValueError("no compressed ELF kernel inside it (xz or gzip)")


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    src, out = Path(sys.argv[1]), Path(sys.argv[2])
    try:
        elf = extract(src.read_bytes())
    except (OSError, ValueError) as e:
        print(f"extract_vmlinux: {src}: {e}", file=sys.stderr)
        return 1
    tmp = out.with_suffix(".tmp")
    tmp.write_bytes(elf)
    tmp.replace(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
