"""Recordings and views of a run: ``fleet.mcap`` (Foxglove's well-known schemas, written as the
run goes), the live Foxglove WebSocket view of a mission (``--live``), and the offline replay
page ``report.html``. docs/visualisation.md says what each shows.

- schemas.py       the channels (topics, schemas) and their messages
- mcap_writer.py   FleetRecorder: the supervisor's and the simulator's one recorder
- live.py          the Foxglove WebSocket server of the recorder's channels
- mcap_read.py     reading a recording back, whole or cut short
- views.py         fleet.mcap + report.html from arrays (simulate) and from an older run folder (export)
- html_report.py   report.html (report.js, report.css, report_body.html) and index.html of a table folder
- layout.py        docs/foxglove-layout.json
"""
