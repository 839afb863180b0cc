#!/usr/bin/env bash
# Installs a CPU Vulkan driver (Mesa's lavapipe) for SAPIEN when the machine has no GPU Vulkan
# driver, and writes .vulkan/lvp_icd.json, which sb3_gasil points the Vulkan loader at.
#   - Debian 12 (bookworm): its own Mesa (22.3.6) is rejected by SAPIEN, so Mesa from
#     bookworm-backports is unpacked into .vulkan/ beside the project; the system Mesa is untouched.
#   - Debian 13 (trixie) and later: the system's own mesa-vulkan-drivers is new enough
#     (>= MIN_MESA_MAJOR); it is installed with apt and the json points at it.
# Idempotent: a second run that finds the driver in place does nothing. A .vulkan.partial left by
# an interrupted run is removed first.
#
#   scripts/install_vulkan.sh           install
#   scripts/install_vulkan.sh --plan    print what it would do (one line: "<plan> <details>"), install nothing
# For tests: OS_RELEASE (default /etc/os-release) and APT_SOURCES_DIR (default
# /etc/apt/sources.list.d) point the detection at other files.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
dest="${VULKAN_DEST:-$here/.vulkan}"
icd="$dest/lvp_icd.json"
os_release="${OS_RELEASE:-/etc/os-release}"
sources_dir="${APT_SOURCES_DIR:-/etc/apt/sources.list.d}"
MIN_MESA_MAJOR=24      # 22.3.6 is rejected ("Supported 0"); 25.0.7 works
mode="${1:-install}"

log() { echo "[vulkan] $*"; }
fail() { echo "[vulkan] $*" >&2; exit 1; }

# --- what to do on this machine --------------------------------------------------------------
codename=""
if [[ -f "$os_release" ]]; then
    codename="$(. "$os_release" && echo "${VERSION_CODENAME:-}")"
fi

# The machine's own Debian deb822 source for the release (mirror and keyring are reused).
debian_source() {
    local f
    for f in "$sources_dir"/*.sources; do
        [[ -f "$f" ]] || continue
        if grep -Eq "^Suites:.*(^| )$1( |$)" <(sed 's/^Suites:/Suites: /' "$f") \
            && grep '^URIs:' "$f" | grep -Eq "/debian/?$"; then
            echo "$f"; return 0
        fi
    done
    return 1
}

plan=""
detail=""
if [[ -f "$icd" ]]; then
    plan="present"; detail="$dest"
elif command -v nvidia-smi >/dev/null 2>&1 || ls /usr/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json >/dev/null 2>&1; then
    plan="nvidia"; detail="no CPU driver needed"
elif ! command -v apt-get >/dev/null 2>&1; then
    plan="no-apt"; detail="install a Vulkan driver yourself (docs/vulkan.md)"
elif [[ "$codename" == "bookworm" ]]; then
    src="$(debian_source bookworm)" || fail "Debian 12 (bookworm), but no deb822 source with 'Suites: bookworm' and a .../debian URI in $sources_dir"
    plan="backports"; detail="$src"
elif [[ -n "$codename" ]]; then
    plan="system"; detail="$codename"
else
    fail "cannot tell the Debian release: no VERSION_CODENAME in $os_release"
fi

if [[ "$mode" == "--plan" ]]; then
    echo "$plan $detail"
    exit 0
fi
[[ "$mode" == "install" ]] || fail "unknown argument '$mode' (expected --plan or nothing)"

case "$plan" in
    present) log "CPU driver already in $dest"; exit 0 ;;
    nvidia) log "NVIDIA driver present; no CPU driver needed"; exit 0 ;;
    no-apt) echo "[vulkan] no apt-get on this machine: $detail" >&2; exit 0 ;;
esac

sudo_cmd=""
if [[ "$(id -u)" != 0 ]]; then sudo_cmd="sudo"; fi
rm -rf "$dest.partial"

write_icd() {  # $1: the folder to write lvp_icd.json into, $2: the driver library
    cat > "$1/lvp_icd.json" <<JSON
{
    "file_format_version": "1.0.0",
    "ICD": {
        "library_path": "$2",
        "api_version": "1.4.305"
    }
}
JSON
}

if [[ "$plan" == "backports" ]]; then
    uris="$(grep '^URIs:' "$detail" | grep -Em1 '/debian/?$')"
    signed="$(grep -m1 '^Signed-By:' "$detail")"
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
    [[ -f "$dest.partial/usr/lib/x86_64-linux-gnu/libvulkan_lvp.so" ]] || fail "libvulkan_lvp.so missing after unpacking"
    write_icd "$dest.partial" "$dest/usr/lib/x86_64-linux-gnu/libvulkan_lvp.so"
else
    $sudo_cmd apt-get update -qq
    $sudo_cmd apt-get install -y -qq libvulkan1 mesa-vulkan-drivers >/dev/null
    version="$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers)"
    major="${version%%.*}"; major="${major##*:}"
    [[ "$major" =~ ^[0-9]+$ && "$major" -ge "$MIN_MESA_MAJOR" ]] \
        || fail "Debian $codename's mesa-vulkan-drivers is $version; SAPIEN needs Mesa >= $MIN_MESA_MAJOR"
    lib="$(dpkg -L mesa-vulkan-drivers | grep -m1 '/libvulkan_lvp.so$')" || fail "mesa-vulkan-drivers $version has no libvulkan_lvp.so"
    mkdir -p "$dest.partial"
    write_icd "$dest.partial" "$lib"
fi
rm -rf "$dest"
mv "$dest.partial" "$dest"
log "CPU driver installed in $dest ($plan)"
