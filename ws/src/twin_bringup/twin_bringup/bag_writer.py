"""rosbag2 writer whose MCAP files carry their CRCs (``rosbags`` writes every CRC as 0).

Pure: no rclpy. :class:`BagWriter` is ``rosbags.rosbag2.Writer`` with an MCAP storage that
writes the CRC-32 of every chunk's uncompressed records when it closes the chunk (so each
closed chunk of a recording that is killed later can be checked on its own), and at close
the data section CRC (``DataEnd``) and the summary CRC (``Footer``), as the MCAP
specification defines them. sqlite3 storage is unchanged (the format has no checksums;
``twin bag verify`` runs SQLite's integrity check instead).
"""

from binascii import crc32
from pathlib import Path
import struct

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter

MCAP_MAGIC = b'\x89MCAP0\r\n'
OP_CHUNK = 0x06
OP_DATA_END = 0x0F
# Chunk record body: message_start_time u64, message_end_time u64, uncompressed_size u64,
# uncompressed_crc u32, ...
CHUNK_CRC_OFFSET = 24
FOOTER_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc


class _CrcMcapWriter(McapWriter):
    """rosbags' MCAP storage, plus the chunk, data section and summary CRCs."""

    def close_chunk(self) -> None:
        crc = crc32(self.chunk.bio.getbuffer())
        start = self.bio.tell()
        super().close_chunk()
        # The chunk record is the first one written at ``start``: opcode, u64 length, body.
        end = self.bio.tell()
        self.bio.seek(start + 9 + CHUNK_CRC_OFFSET)
        self.bio.write(struct.pack('<I', crc))
        self.bio.seek(end)

    def close(self, version: int, metadata: str) -> None:
        super().close(version, metadata)
        seal_mcap(self.path)


def data_section_crc(data: bytes) -> tuple[int | None, int]:
    """The offset of the ``DataEnd`` record (None: no such record) and the CRC-32 of every
    byte before it, from the leading magic on (MCAP specification, record DataEnd)."""
    offset, crc = len(MCAP_MAGIC), crc32(data[: len(MCAP_MAGIC)])
    while offset + 9 <= len(data):
        opcode = data[offset]
        (length,) = struct.unpack_from('<Q', data, offset + 1)
        if opcode == OP_DATA_END:
            return offset, crc
        end = offset + 9 + length
        crc = crc32(data[offset:end], crc)
        offset = end
    return None, crc


def summary_crc(data: bytes) -> tuple[int, int]:
    """The offset of the footer's ``summary_crc`` field and the CRC-32 it must hold: of every
    byte from the summary start up to that field (MCAP specification, record Footer)."""
    footer = len(data) - len(MCAP_MAGIC) - FOOTER_SIZE
    (summary_start,) = struct.unpack_from('<Q', data, footer + 9)
    field_offset = footer + FOOTER_SIZE - 4
    return field_offset, crc32(data[summary_start:field_offset]) if summary_start else 0


def seal_mcap(path: Path) -> None:
    """Write the data section CRC and the summary CRC of a closed MCAP file in place."""
    with Path(path).open('r+b') as bio:
        data = bio.read()
        data_end, crc = data_section_crc(data)
        if data_end is not None:
            bio.seek(data_end + 9)
            bio.write(struct.pack('<I', crc))
        field_offset, crc = summary_crc(data)
        bio.seek(field_offset)
        bio.write(struct.pack('<I', crc))


class BagWriter(Writer):
    """``rosbags.rosbag2.Writer`` writing MCAP files with their CRCs."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _CrcMcapWriter}
