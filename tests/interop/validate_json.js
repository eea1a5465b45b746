// Validates the JSON messages of a tca recording (as extract_json.py wrote
// them) against Foxglove's published JSON Schemas (npm @foxglove/schemas)
// for the Foxglove types, and against the repository's schemas/json for the
// tca types, with ajv. Also checks that the schemas embedded in the
// recording are the repository's.
//
// usage: node validate_json.js DIR REPO_SCHEMAS_DIR   (NODE_PATH: node_modules)
"use strict";
const fs = require("fs");
const path = require("path");
const Ajv = require("ajv");
const foxglove = require("@foxglove/schemas/jsonschema");

const [dir, repoSchemas] = process.argv.slice(2);
const ajv = new Ajv({ strict: false, allErrors: true });
// Foxglove's schemas use contentEncoding, which ajv treats as an annotation.
const cases = [
  ["tca_ring", foxglove.PointCloud, "foxglove.PointCloud.json"],
  ["tca_spacetime", foxglove.CompressedImage, "foxglove.CompressedImage.json"],
  ["tca_state", null, "tca.State.json"],
  ["tca_metrics", null, "tca.Metrics.json"],
];
let failed = false;
for (const [name, official, ours] of cases) {
  const file = path.join(dir, name + ".jsonl");
  const oursSchema = JSON.parse(fs.readFileSync(path.join(repoSchemas, ours), "utf8"));
  const embedded = JSON.parse(fs.readFileSync(path.join(dir, name + ".schema.json"), "utf8"));
  if (JSON.stringify(embedded) !== JSON.stringify(oursSchema)) {
    console.error(`FAIL: ${name}: embedded schema differs from schemas/json/${ours}`);
    failed = true;
  }
  const validators = [["ours", ajv.compile(oursSchema)]];
  if (official) validators.push(["@foxglove/schemas", ajv.compile(official)]);
  const lines = fs.readFileSync(file, "utf8").split("\n").filter((l) => l.length > 0);
  if (lines.length === 0) {
    console.error(`FAIL: ${name}: no messages`);
    failed = true;
  }
  for (const [label, validate] of validators) {
    let bad = 0;
    for (const line of lines) {
      const msg = JSON.parse(line);
      if (!validate(msg)) {
        if (bad === 0) console.error(`FAIL: ${name} vs ${label}: ${ajv.errorsText(validate.errors)}`);
        bad++;
      }
      // contentEncoding is only an annotation for ajv: check the base64 itself.
      for (const key of ["data", "speed"]) {
        if (typeof msg[key] === "string" && !/^[A-Za-z0-9+/]*={0,2}$/.test(msg[key])) bad++;
      }
    }
    // The validator must reject a broken message, or the check proves nothing.
    const broken = JSON.parse(lines[0]);
    broken[Object.keys(broken).find((k) => k !== "timestamp")] = { not: "valid" };
    if (validate(broken)) {
      console.error(`FAIL: ${name} vs ${label}: a broken message validates`);
      bad++;
    }
    if (bad > 0) failed = true;
    console.log(`${bad === 0 ? "ok" : "FAIL"}: ${name}: ${lines.length} messages against ${label} (${bad} invalid)`);
  }
}
process.exit(failed ? 1 : 0);
