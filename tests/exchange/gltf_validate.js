// Run the Khronos glTF validator (npm gltf-validator) on each file given; print one JSON array of
// {file, issues} on stdout. Usage: node gltf_validate.js VALIDATOR_DIR FILE...
// A .gltf's external buffers and images are read from the file's own directory.
const fs = require("fs");
const path = require("path");
const validator = require(process.argv[2]);
(async () => {
  const out = [];
  for (const file of process.argv.slice(3)) {
    const external = (uri) => fs.promises.readFile(path.join(path.dirname(file), decodeURIComponent(uri)))
      .then((data) => new Uint8Array(data));
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)),
                                                 {uri: file, maxIssues: 500, externalResourceFunction: external});
    out.push({file, issues: report.issues});
  }
  process.stdout.write(JSON.stringify(out));
})().catch((e) => { console.error(String(e)); process.exit(2); });
