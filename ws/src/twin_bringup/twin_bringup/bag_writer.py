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

from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter

MCAP_MAGIC = b'\x89MCAP0\r\n'
OP_CHUNK = 0x06
OP_DATA_END = 0x0F
# Chunk record body: message_start_time u64, message_end_time u64, uncompressed_size u64,
# uncompressed_crc u32, ...
CHUNK_CRC_OFFSET = 24
FOOTER_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc


# Message record: opcode 0x05, u64 record length, then channel_id u16, sequence u32,
# log_time u64, publish_time u64 (MCAP specification), then the data.
_MESSAGE = struct.Struct('<BQHIQQ')
_MESSAGE_FIELDS = 2 + 4 + 8 + 8
CHUNK_LIMIT = 2**20  # rosbags' chunk size: a chunk closes once it holds more bytes


class _CrcMcapWriter(McapWriter):
    """rosbags' MCAP storage, plus the chunk, data section and summary CRCs, and a
    message write of one ``struct`` pack (rosbags' writes each field through a BytesIO:
    about 20 us a message, the recorder's largest cost at 1 kHz; the bytes are the same)."""

    def write(self, connection, timestamp: int, data: bytes | memoryview) -> None:
        cid, chunk = connection.id, self.chunk
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        self.channel_stats[cid] += 1
        bio = chunk.bio
        chunk.msgs[cid].append((timestamp, bio.tell()))
        bio.write(_MESSAGE.pack(0x05, _MESSAGE_FIELDS + len(data), cid, 0, timestamp, timestamp))
        bio.write(data)
        if bio.tell() > CHUNK_LIMIT:
            self.close_chunk()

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
    """``rosbags.rosbag2.Writer`` writing MCAP files with their CRCs; ``write`` checks the
    connection by its id (rosbags compares it with every connection's fields)."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _CrcMcapWriter}

    def write(self, connection, timestamp: int, data: bytes | memoryview) -> None:
        counts = self.counts
        if self.compression_mode == CompressionMode.MESSAGE or connection.id not in counts:
            super().write(connection, timestamp, data)  # compression, or its errors
            return
        if not self.storage:
            raise WriterError('Bag was not opened.')
        self.storage.write(connection, timestamp, data)
        counts[connection.id] += 1
        if timestamp < self.min_timestamp:
            self.min_timestamp = timestamp
        if timestamp > self.max_timestamp:
            self.max_timestamp = timestamp
