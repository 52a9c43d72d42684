#!/usr/bin/env bash
# Re-vendor the JavaScript that mpjax's HTML view (mpjax.host.render.write_html) inlines, so that
# its pages work without network access: three.js, its OrbitControls, lil-gui and pako's
# inflate, at the versions brax's viewer (brax/visualizer/index.html) loads from its CDNs.
# brax's own viewer modules are read from the installed brax package at write time.
# Needs npm (the npm registry); writes mpjax/host/viewer_js/.
set -euo pipefail
cd "$(dirname "$0")/.."
out=mpjax/host/viewer_js
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
(cd "$tmp" && npm pack --silent three@0.150.1 lil-gui@0.18.0 pako@2.1.0 >/dev/null)
for pkg in three-0.150.1 lil-gui-0.18.0 pako-2.1.0; do
  mkdir -p "$tmp/$pkg" && tar xzf "$tmp/$pkg.tgz" -C "$tmp/$pkg"
done
mkdir -p "$out"
cp "$tmp/three-0.150.1/package/build/three.min.js" "$out/"
cp "$tmp/three-0.150.1/package/examples/jsm/controls/OrbitControls.js" "$out/"
cp "$tmp/lil-gui-0.18.0/package/dist/lil-gui.esm.min.js" "$out/"
cp "$tmp/pako-2.1.0/package/dist/pako_inflate.min.js" "$out/"
# r150 ships no minified ES module: the page loads the minified classic build (global THREE) and
# this module re-exports every name of three.module.js's export list from it
names=$(tail -n 1 "$tmp/three-0.150.1/package/build/three.module.js" | sed -e 's/^export {//' -e 's/};$//')
printf '// three@0.150.1 as an ES module over the classic build (window.THREE); scripts/vendor_viewer_js.sh\nexport const {%s} = globalThis.THREE;\n' \
  "$names" >"$out/three-shim.js"
{
  echo "three.js r150.1 (three@0.150.1: build/three.min.js, examples/jsm/controls/OrbitControls.js)"; echo
  cat "$tmp/three-0.150.1/package/LICENSE"; echo
  echo "----------------------------------------------------------------"
  echo "lil-gui 0.18.0 (dist/lil-gui.esm.min.js)"; echo
  cat "$tmp/lil-gui-0.18.0/package/LICENSE.md"; echo
  echo "----------------------------------------------------------------"
  echo "pako 2.1.0 (dist/pako_inflate.min.js)"; echo
  cat "$tmp/pako-2.1.0/package/LICENSE"
} >"$out/LICENSES.txt"
ls -l "$out"
