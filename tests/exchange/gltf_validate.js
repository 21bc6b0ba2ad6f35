// Run the Khronos glTF validator (npm gltf-validator) on each file given; print one JSON array of
// {file, issues} on stdout. Usage: node gltf_validate.js VALIDATOR_DIR FILE...
const fs = require("fs");
const validator = require(process.argv[2]);
(async () => {
  const out = [];
  for (const file of process.argv.slice(3)) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {uri: file, maxIssues: 500});
    out.push({file, issues: report.issues});
  }
  process.stdout.write(JSON.stringify(out));
})().catch((e) => { console.error(String(e)); process.exit(2); });
