"""Recording: a rig's Zenoh telemetry (and CAN bus) into MCAP, and reading it back.

- :mod:`hil.recording.writer`: the file's channels, schemas and metadata
  (:class:`~hil.recording.writer.RecordingWriter`);
- :mod:`hil.recording.recorder`: the recorder process (``hil record``);
- :mod:`hil.recording.can_tap`: passive CAN listening on its own thread;
- :mod:`hil.recording.continuity`: cycle-index continuity of the state stream;
- :mod:`hil.recording.reader`: a recording read back, finished or cut short
  (:func:`~hil.recording.reader.read_recording`).
"""
