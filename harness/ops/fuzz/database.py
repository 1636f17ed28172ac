"""The example database of a campaign, kept by the campaign driver and relayed to its search lanes.

Hypothesis keeps the failing examples it finds (and its shrinks) in an example database; a campaign's
lives in ``DIR/hypothesis/`` (a :class:`hypothesis.database.DirectoryBasedExampleDatabase`), written
by the driver only.  A lane (possibly on another machine of a Dask cluster) searches with a
:class:`RelayDatabase`: an in-memory copy of what it was given, whose every change is also sent to
the driver as a message (``("db", op, key, value[, dest])``) and applied there by
:func:`apply_change`.  The keys the database holds are listed in ``DIR/hypothesis.keys`` (one hex
key a line) so that the driver can hand the stored examples to a lane that replays them.
"""
from __future__ import annotations

from pathlib import Path

from hypothesis.database import DirectoryBasedExampleDatabase, ExampleDatabase


class RelayDatabase(ExampleDatabase):
    """In-memory example database that reports every change through ``emit(message)``."""

    def __init__(self, snapshot: dict | None = None, emit=None):
        super().__init__()
        self.data: dict[bytes, set[bytes]] = {bytes(k): {bytes(v) for v in vs} for k, vs in (snapshot or {}).items()}
        self.emit = emit or (lambda message: None)

    def __repr__(self) -> str:
        return f"RelayDatabase({sum(len(v) for v in self.data.values())} examples)"

    def fetch(self, key: bytes):
        yield from sorted(self.data.get(bytes(key), ()))

    def save(self, key: bytes, value: bytes) -> None:
        key, value = bytes(key), bytes(value)
        values = self.data.setdefault(key, set())
        if value not in values:
            values.add(value)
            self.emit({"type": "db", "op": "save", "key": key, "value": value})

    def delete(self, key: bytes, value: bytes) -> None:
        key, value = bytes(key), bytes(value)
        values = self.data.get(key, set())
        if value in values:
            values.discard(value)
            self.emit({"type": "db", "op": "delete", "key": key, "value": value})

    def move(self, src: bytes, dest: bytes, value: bytes) -> None:
        src, dest, value = bytes(src), bytes(dest), bytes(value)
        if src == dest:
            self.save(src, value)
            return
        self.data.get(src, set()).discard(value)
        self.data.setdefault(dest, set()).add(value)
        self.emit({"type": "db", "op": "move", "key": src, "value": value, "dest": dest})


class CampaignDatabase:
    """The driver's side: the directory database and its list of keys."""

    def __init__(self, out_dir):
        self.path = Path(out_dir) / "hypothesis"
        self.keys_file = Path(out_dir) / "hypothesis.keys"
        self.db = DirectoryBasedExampleDatabase(self.path)
        self.keys: set[bytes] = set()
        if self.keys_file.is_file():
            for line in self.keys_file.read_text().split():
                try:
                    self.keys.add(bytes.fromhex(line))
                except ValueError:
                    continue

    def snapshot(self) -> dict[bytes, list[bytes]]:
        """Every stored example, by key."""
        return {k: sorted(self.db.fetch(k)) for k in sorted(self.keys)}

    def count(self) -> int:
        return sum(len(v) for v in self.snapshot().values())

    def _note_key(self, key: bytes) -> None:
        if key not in self.keys:
            self.keys.add(key)
            tmp = self.keys_file.with_name(self.keys_file.name + ".tmp")
            tmp.write_text("".join(k.hex() + "\n" for k in sorted(self.keys)))
            tmp.replace(self.keys_file)

    def apply_change(self, message: dict) -> None:
        op, key, value = message["op"], bytes(message["key"]), bytes(message["value"])
        if op == "save":
            self._note_key(key)
            self.db.save(key, value)
        elif op == "delete":
            self.db.delete(key, value)
        elif op == "move":
            dest = bytes(message["dest"])
            self._note_key(dest)
            self.db.move(key, dest, value)
