#!/usr/bin/env bash
# Opens a grasp report in headless Chromium and checks it the way a reader would see it:
#   - every <img> loaded (complete, with a non-zero natural size);
#   - no console errors (the page has no scripts: any console message fails), no uncaught
#     exceptions, no failed resource loads;
#   - no reference to the network (the report folder must be self-contained);
# and saves a screenshot of the top of the page.
#
# Usage: tests/browser/check_report.sh REPORT_DIR SCREENSHOT.png
#   REPORT_DIR: the folder holding index.html (a report stage's `report/` output).
#   CHROMIUM (env): the browser binary, default /usr/bin/chromium
#                   (Debian: apt-get install -y --no-install-recommends chromium).
# Exit status 0 when every check passes, 1 when one fails, 2 on usage errors.
#
# How: the page is copied to a scratch folder and a small checker script is inserted at the top
# of its <head>. It records errors (window `error` events in the capture phase, which include
# failed image loads; console.error; unhandled rejections) and, on `load`, every image's state,
# into a <pre id="grasp-browser-check"> element; `--dump-dom` prints the DOM after the page
# settled (`--virtual-time-budget`). Chromium's own console log (`--enable-logging=stderr`) is
# searched as well. The screenshot is taken of the unmodified page.
set -euo pipefail

if [[ $# -ne 2 ]]; then
  echo "usage: $0 REPORT_DIR SCREENSHOT.png" >&2
  exit 2
fi
report_dir=$(cd "$1" && pwd)
screenshot=$2
index="$report_dir/index.html"
chromium=${CHROMIUM:-/usr/bin/chromium}
[[ -f "$index" ]] || { echo "FAIL: $index does not exist" >&2; exit 2; }
[[ -x "$chromium" ]] || {
  echo "FAIL: $chromium not found (apt-get install -y --no-install-recommends chromium)" >&2
  exit 2
}

scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT

run_chromium() {
  # The flags of a quiet, offline, throw-away browser; extra flags follow.
  timeout 120 "$chromium" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
    --disable-background-networking --disable-component-update --disable-sync \
    --disable-dev-shm-usage --user-data-dir="$(mktemp -d -p "$scratch")" "$@"
}

failures=()

# 1. Self-contained: no http(s) URL in a src or href, no @import or url() to the network.
if grep -Eqi '(src|href)=["'"'"']?(https?:)?//|url\((["'"'"'])?(https?:)?//|@import' "$index"; then
  failures+=("the page references the network: $(grep -Eoi '(src|href)=["'"'"']?(https?:)?//[^"'"'"' >]*' "$index" | head -3 | tr '\n' ' ')")
fi

# 2. Images and console, from the DOM after load.
mkdir -p "$scratch/report"
cp -R "$report_dir/." "$scratch/report/"
checker='<script>(function(){var log=[];function add(s){log.push(s);}
window.addEventListener("error",function(e){var t=e.target;if(t&&t!==window&&(t.src||t.href)){add("ERROR resource failed to load: "+(t.src||t.href));}else{add("ERROR "+(e.message||"error")+" at "+(e.filename||"?")+":"+(e.lineno||0));}},true);
window.addEventListener("unhandledrejection",function(e){add("ERROR unhandled rejection: "+e.reason);});
var ce=console.error;console.error=function(){add("ERROR console.error: "+Array.prototype.join.call(arguments," "));return ce.apply(console,arguments);};
window.addEventListener("load",function(){var imgs=document.images;add("IMAGES "+imgs.length);
for(var i=0;i<imgs.length;i++){var m=imgs[i];if(m.complete&&m.naturalWidth>0&&m.naturalHeight>0){add("OK "+m.getAttribute("src")+" "+m.naturalWidth+"x"+m.naturalHeight);}else{add("BROKEN "+m.getAttribute("src"));}}
var p=document.createElement("pre");p.id="grasp-browser-check";p.textContent="\n"+log.join("\n")+"\nEND\n";document.body.appendChild(p);});})();</script>'
python3 - "$scratch/report/index.html" "$checker" <<'PY'
import sys
path, script = sys.argv[1], sys.argv[2]
html = open(path, encoding="utf-8").read()
i = html.find("<head>")
if i < 0:
    sys.exit("no <head> in the page")
open(path, "w", encoding="utf-8").write(html[: i + 6] + script + html[i + 6 :])
PY
run_chromium --enable-logging=stderr --v=0 --virtual-time-budget=15000 --dump-dom \
  "file://$scratch/report/index.html" >"$scratch/dom.html" 2>"$scratch/chromium.log" || {
  echo "chromium exited with $? (log below)" >&2
  tail -20 "$scratch/chromium.log" >&2
  failures+=("chromium did not finish --dump-dom")
}
check=$(python3 - "$scratch/dom.html" <<'PY'
import html, re, sys
dom = open(sys.argv[1], encoding="utf-8", errors="replace").read()
m = re.search(r'<pre id="grasp-browser-check">(.*?)</pre>', dom, re.S)
print(html.unescape(m.group(1)).strip() if m else "NO-CHECK-OUTPUT")
PY
)
if [[ "$check" == NO-CHECK-OUTPUT ]] || ! grep -q '^END$' <<<"$check"; then
  failures+=("the checker did not run (the load event never came?)")
fi
images=$(grep -Eo '^IMAGES [0-9]+' <<<"$check" | awk '{print $2}' || true)
ok=$(grep -c '^OK ' <<<"$check" || true)
expected=$(grep -o '<img ' "$index" | wc -l)
while IFS= read -r line; do
  [[ -n "$line" ]] && failures+=("$line")
done < <(grep -E '^(BROKEN|ERROR) ' <<<"$check" || true)
if [[ "${images:-0}" -ne "$expected" ]]; then
  failures+=("the page has $expected <img> tags but the browser saw ${images:-0}")
fi
# Chromium's console log: the report has no scripts, so any console message is a fault.
while IFS= read -r line; do
  [[ -n "$line" ]] && failures+=("console: $line")
done < <(grep -E 'CONSOLE|Uncaught|Failed to load resource|ERR_FILE_NOT_FOUND' "$scratch/chromium.log" \
           | grep -v 'grasp-browser-check' | head -20 || true)

# 3. Screenshot of the unmodified page.
mkdir -p "$(dirname "$screenshot")"
rm -f "$screenshot"
run_chromium --hide-scrollbars --window-size=1280,2000 --virtual-time-budget=15000 \
  --screenshot="$(cd "$(dirname "$screenshot")" && pwd)/$(basename "$screenshot")" \
  "file://$index" >"$scratch/shot.log" 2>&1 || true
if [[ ! -s "$screenshot" ]] || [[ "$(head -c 8 "$screenshot" | od -An -tx1 | tr -d ' \n')" != 89504e470d0a1a0a ]]; then
  failures+=("no screenshot written to $screenshot")
  tail -5 "$scratch/shot.log" >&2 || true
fi

echo "report:     $index"
echo "images:     ${ok:-0} of $expected loaded"
echo "screenshot: $screenshot"
if [[ ${#failures[@]} -gt 0 ]]; then
  printf 'FAIL: %s\n' "${failures[@]}"
  exit 1
fi
echo "PASS: every image loaded, no console errors, no network references"
