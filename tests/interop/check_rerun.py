"""Checks what `rerun mcap convert` made of a tca recording, with rerun's
own chunk reader.

usage: check_rerun.py RECORDING.rrd

The .rrd must hold an image entity for /tca/spacetime, a points entity
with colours for /tca/ring, and /tca/metrics decoded into its fields.
"""

import sys

from rerun import chunk

from common import check

METRIC_FIELDS = {"step", "density", "mean_speed", "flow", "stopped", "p", "p0", "vehicles", "warmup"}


def main():
    path = sys.argv[1]
    columns = {}
    rows = {}
    metric_fields = set()
    last_metrics = None
    media_types = set()
    for c in chunk.RrdReader(path).stream():
        rb = c.to_record_batch()
        columns.setdefault(c.entity_path, set()).update(rb.schema.names)
        if c.is_static:
            continue
        rows[c.entity_path] = rows.get(c.entity_path, 0) + c.num_rows
        if c.entity_path == "/tca/spacetime" and "EncodedImage:media_type" in rb.schema.names:
            for v in rb.column("EncodedImage:media_type").to_pylist():
                media_types.update(v or [])
        if c.entity_path == "/tca/metrics":
            col = "tca.Metrics:message"
            check(col in rb.schema.names, f"/tca/metrics columns: {rb.schema.names}")
            item = rb.schema.field(col).type.value_type
            metric_fields |= {item.field(i).name for i in range(item.num_fields)}
            last_metrics = rb.column(col)[c.num_rows - 1].as_py()[0]

    # The PNG becomes an encoded image that the viewer decodes.
    check("EncodedImage:blob" in columns.get("/tca/spacetime", ()), f"no image on /tca/spacetime: {columns.get('/tca/spacetime')}")
    check(media_types == {"image/png"}, f"space-time media types {media_types}")
    check("Points3D:positions" in columns.get("/tca/ring", ()), f"no points on /tca/ring: {columns.get('/tca/ring')}")
    # Colours come from the red/green/blue fields of the point cloud.
    check("Points3D:colors" in columns["/tca/ring"], f"no point colours on /tca/ring: {columns['/tca/ring']}")
    check(METRIC_FIELDS <= metric_fields, f"metrics fields {sorted(metric_fields)}")
    check(rows.get("/tca/metrics", 0) == rows.get("/tca/state", -1), f"rows {rows}")
    check(last_metrics is not None and 0 < last_metrics["density"] <= 1, f"last metrics {last_metrics}")
    print(f"ok: {path}: rows {dict(sorted(rows.items()))}; metrics fields {sorted(metric_fields)}")


if __name__ == "__main__":
    main()
