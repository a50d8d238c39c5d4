#!/usr/bin/env bash
# Fetches the browser libraries of `wbc view`'s page from the npm registry into vendor/:
# the exact distributed files of pinned versions, checked against pinned integrity hashes,
# with their licences. The files are committed (and embedded in the binary), so nothing is
# fetched at build or run time; run this only to change a version (then update the pins
# here and in vendor/VERSIONS, which the tests check the files against).
#
#   three 0.187.0 (MIT): the renderer, and the STL and Collada loaders urdf-loader imports;
#   urdf-loader 0.13.1 (Apache-2.0): the URDF reader. Its package ships no licence file;
#     the Apache-2.0 text is SPDX's, from spdx-license-list 6.10.0.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out="$here/vendor"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# name version sha512 (base64, as npm's "integrity")
fetch() {
  local name=$1 version=$2 integrity=$3
  (cd "$tmp" && npm pack "$name@$version" --silent >/dev/null)
  local tgz="$tmp/$name-$version.tgz"
  local got
  got=$(openssl dgst -sha512 -binary "$tgz" | base64 -w0)
  if [ "sha512-$got" != "$integrity" ]; then
    echo "error: $name@$version: integrity sha512-$got, pinned $integrity" >&2
    exit 1
  fi
  mkdir -p "$tmp/$name"
  tar xzf "$tgz" -C "$tmp/$name"
}

fetch three 0.187.0 'sha512-Qiu7R+Cmh8CstZsY1uJOSWnVlfo7ZtNLV7mF8Jltk3LB3AtDu9cRZlcnRKkAk8Y4z6KKw35z7Y7Urd7jWY8etA=='
fetch urdf-loader 0.13.1 'sha512-bHHoh0Yxrgrw91dPAmVnzKleA8HiVMeHy6xYqOVRw3LuZ2hDOwUiQVCbrzPZckO5S30F1Yym8zLCINN0HfcM3w=='
fetch spdx-license-list 6.10.0 'sha512-wF3RhDFoqdu14d1Prv6c8aNU0FSRuSFJpNjWeygIZcNZEwPxp7I5/Hwo8j6lSkBKWAIkSQrKefrC5N0lvOP0Gw=='

rm -rf "$out"
copy() { # package file
  mkdir -p "$(dirname "$out/$1/$2")"
  cp "$tmp/$1/package/$2" "$out/$1/$2"
}
for f in LICENSE package.json build/three.module.js build/three.core.js \
  examples/jsm/controls/OrbitControls.js \
  examples/jsm/loaders/STLLoader.js examples/jsm/loaders/ColladaLoader.js \
  examples/jsm/loaders/TGALoader.js examples/jsm/loaders/collada/ColladaParser.js \
  examples/jsm/loaders/collada/ColladaComposer.js; do
  copy three "$f"
done
for f in package.json README.md src/URDFLoader.js src/URDFClasses.js; do
  copy urdf-loader "$f"
done
python3 -c 'import json,sys; sys.stdout.write(json.load(open(sys.argv[1]))["licenseText"])' \
  "$tmp/spdx-license-list/package/licenses/Apache-2.0.json" > "$out/urdf-loader/LICENSE"

# What the tests check the committed files against.
(cd "$out" && find . -type f ! -name VERSIONS | sort | xargs sha256sum) > "$out/VERSIONS"
echo "vendored into $out:"
cat "$out/VERSIONS"
