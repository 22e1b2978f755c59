#!/usr/bin/env node
// Validates glTF 2.0 files (.glb or .gltf) with the Khronos glTF validator (npm package gltf-validator).
// Usage: node validate.mjs [--json] FILE...
// Prints, for each file, the counts of errors, warnings, infos and hints, then each reported issue on its own line
// ("severity CODE pointer: message"). --json prints the validator's whole report instead. Exits 1 if any file has an
// error, 2 on bad usage or an unreadable file, 0 otherwise.
import { readFile } from 'node:fs/promises';
import { basename } from 'node:path';
import * as validator from 'gltf-validator';

const severities = ['error', 'warning', 'info', 'hint'];

async function main(argv) {
  const json = argv.includes('--json');
  const files = argv.filter((a) => a !== '--json');
  if (files.length === 0) {
    console.error('usage: node validate.mjs [--json] FILE...');
    return 2;
  }
  let failed = false;
  for (const file of files) {
    let bytes;
    try {
      bytes = new Uint8Array(await readFile(file));
    } catch (e) {
      console.error(`${file}: cannot read (${e.message})`);
      return 2;
    }
    let report;
    try {
      // No external resources: everything hyperskin writes lives in the GLB's binary chunk.
      report = await validator.validateBytes(bytes, { uri: basename(file), maxIssues: 0 });
    } catch (e) {
      console.error(`${file}: the validator could not read it (${e})`);
      return 2;
    }
    const issues = report.issues;
    if (json) {
      console.log(JSON.stringify(report, null, 2));
    } else {
      console.log(`${file}: glTF validator ${report.validatorVersion}: ${issues.numErrors} errors, ` +
                  `${issues.numWarnings} warnings, ${issues.numInfos} infos, ${issues.numHints} hints`);
      for (const m of issues.messages) {
        console.log(`  ${severities[m.severity] ?? m.severity} ${m.code} ${m.pointer ?? ''}: ${m.message}`);
      }
    }
    if (issues.numErrors > 0) failed = true;
  }
  return failed ? 1 : 0;
}

process.exitCode = await main(process.argv.slice(2));
