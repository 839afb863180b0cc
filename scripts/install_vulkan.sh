#!/usr/bin/env bash
# Installs a CPU Vulkan driver (Mesa lavapipe from Debian bookworm-backports)
# into .vulkan/ when the machine has no GPU Vulkan driver. SAPIEN refuses the
# lavapipe of Debian bookworm itself, so the newer Mesa is unpacked beside the
# project instead of replacing the system one. Idempotent: a second run that
# finds the driver in place does nothing.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
dest="$here/.vulkan"
icd="$dest/lvp_icd.json"

if [[ -f "$icd" ]]; then
    echo "[vulkan] CPU driver already in $dest"
    exit 0
fi
if command -v nvidia-smi >/dev/null 2>&1 || ls /usr/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json >/dev/null 2>&1; then
    echo "[vulkan] NVIDIA driver present; no CPU driver needed"
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "[vulkan] no apt-get on this machine: install a Vulkan driver yourself (see README, 'Vulkan')" >&2
    exit 0
fi

sudo_cmd=""
if [[ "$(id -u)" != 0 ]]; then sudo_cmd="sudo"; fi

# Reuse the machine's own Debian source (mirror and keyring), only changing the suite.
src_file=""
for f in /etc/apt/sources.list.d/*.sources; do
    if grep -q "Suites:.*bookworm" "$f" 2>/dev/null && grep -q "debian$" <(grep '^URIs:' "$f"); then src_file="$f"; break; fi
done
if [[ -z "$src_file" ]]; then
    echo "[vulkan] no Debian bookworm deb822 source found in /etc/apt/sources.list.d" >&2
    exit 1
fi
uris="$(grep -m1 '^URIs:' "$src_file")"
signed="$(grep -m1 '^Signed-By:' "$src_file")"
bp=/etc/apt/sources.list.d/sb3-gasil-backports.sources
if [[ ! -f "$bp" ]]; then
    printf 'Types: deb\n%s\nSuites: bookworm-backports\nComponents: main\n%s\n' "$uris" "$signed" | $sudo_cmd tee "$bp" >/dev/null
fi
$sudo_cmd apt-get update -qq
$sudo_cmd apt-get install -y -qq libvulkan1 >/dev/null

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
(cd "$tmp" && apt-get download -qq mesa-vulkan-drivers/bookworm-backports libdrm2/bookworm-backports libdrm-amdgpu1/bookworm-backports)
mkdir -p "$dest.partial"
for deb in "$tmp"/*.deb; do dpkg -x "$deb" "$dest.partial"; done
lib="$dest.partial/usr/lib/x86_64-linux-gnu"
[[ -f "$lib/libvulkan_lvp.so" ]] || { echo "[vulkan] libvulkan_lvp.so missing after unpacking" >&2; exit 1; }
rm -rf "$dest"
mv "$dest.partial" "$dest"
cat > "$icd" <<JSON
{
    "file_format_version": "1.0.0",
    "ICD": {
        "library_path": "$dest/usr/lib/x86_64-linux-gnu/libvulkan_lvp.so",
        "api_version": "1.4.305"
    }
}
JSON
echo "[vulkan] CPU driver installed in $dest"
