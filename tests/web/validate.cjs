// Validate a .glb/.gltf with the Khronos glTF validator (npm gltf-validator).
//   node tests/web/validate.cjs file.glb    -> prints the report's JSON on stdout
const fs = require("fs");
const path = require("path");
const validator = require("gltf-validator");

const file = process.argv[2];
const data = new Uint8Array(fs.readFileSync(file));
validator.validateBytes(data, {
  uri: path.basename(file),
  maxIssues: 200,
  externalResourceFunction: (uri) => new Promise((resolve, reject) => {
    fs.readFile(path.join(path.dirname(file), decodeURIComponent(uri)), (err, bytes) =>
      err ? reject(err.toString()) : resolve(new Uint8Array(bytes)));
  }),
}).then((report) => {
  process.stdout.write(JSON.stringify(report));
}).catch((error) => {
  process.stderr.write(String(error) + "\n");
  process.exit(2);
});
