"""Serial IMUs: datagram layouts (the bytes), their framing in a byte stream and the profiles that give
the layouts' fields their meaning.

- :mod:`.layout`: a datagram's bytes as fields in order (types, byte order), its checksum and
  terminator; ``unpack`` and ``pack`` are inverse (the emulator's encoder is the decoder's layout);
- :mod:`.framer`: datagrams found in a byte stream by their header and checksum, every other byte
  counted, resynchronised at the first good datagram after noise.
"""

from .framer import DatagramFramer
from .layout import FIELD_TYPES, Checksum, Field, Layout

__all__ = ["FIELD_TYPES", "Checksum", "DatagramFramer", "Field", "Layout"]
