"""Batches of serial codes: one part, a list of payloads, one embedded,
sliced and checked G-code per payload, and a manifest of which is which
(`qr3d batch`, docs/batch.md).

* `payloads`: the list (CSV or text), checked before any work;
* `work`: one code, as a worker runs it (the part with the row's payload,
  embedded, sliced, checked from its own G-code's roads);
* `manifest`: manifest.csv / manifest.jsonl, written atomically as rows
  finish, and resuming;
* `run`: the driver and its engines (Dask distributed; or inline).
"""
