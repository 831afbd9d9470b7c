#!/usr/bin/env bash
# Rebuild src/dresser/report/vendor/three.min.js, the three.js subset that dresser's HTML reports embed.
# Reproducible: exact versions from package-lock.json (npm ci), a fixed esbuild version and options; the output's
# SHA-256 is recorded in vendor/MANIFEST.json and checked by tests/test_report.py. Needs Node.js and npm, but only
# to rebuild: the built file is committed, so installing or using dresser never needs them.
set -euo pipefail
cd "$(dirname "$0")"
npm ci --no-audit --no-fund --ignore-scripts --silent
vendor=../../src/dresser/report/vendor
mkdir -p "$vendor"
node_modules/.bin/esbuild entry.js --bundle --minify --format=iife --global-name=DRESSER_THREE \
  --legal-comments=inline --target=es2020 --log-level=warning --outfile="$vendor/three.min.js"
cp node_modules/three/LICENSE "$vendor/LICENSE.three.txt"
three=$(node -p "require('./node_modules/three/package.json').version")
esbuild=$(node -p "require('./node_modules/esbuild/package.json').version")
sha=$(sha256sum "$vendor/three.min.js" | cut -d' ' -f1)
cat > "$vendor/MANIFEST.json" <<JSON
{
  "file": "three.min.js",
  "three": "$three",
  "esbuild": "$esbuild",
  "entry": "tools/viewer/entry.js",
  "license": "MIT (LICENSE.three.txt)",
  "sha256": "$sha"
}
JSON
echo "three $three, esbuild $esbuild: $vendor/three.min.js $(wc -c < "$vendor/three.min.js") bytes, sha256 $sha"
