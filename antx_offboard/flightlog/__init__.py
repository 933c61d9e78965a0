"""Flight log (DESIGN.md "Flight log"): one MCAP file per flight, JSON-schema channels.

- ``schemas``: the topics, their JSON schemas (units in field names) and a tiny validator
- ``writer``: ``FlightLog`` (non-blocking writes into a pipe to a writer process that encodes,
  compresses and flushes chunks periodically) and
  ``flight_log_path``
- ``reader``: ``open_log`` (robust to truncated files), messages decoded to dicts, metadata
- ``tables``: columnar numpy view per channel; ``export``: CSV / MAT and identification arrays;
  ``plot``: PNG figures; ``info``: ``log info`` / ``log list``

Importing this package imports nothing heavy; import the module you need.
"""
