#!/usr/bin/env bash
# Makes sure Debian's PostgreSQL server binaries are present (/usr/lib/postgresql/<major>/bin), for
# Optuna studies shared by several tune workers and for the test that runs two of them on a
# throwaway cluster. Idempotent; without apt-get it only says what is missing.
set -euo pipefail
if compgen -G "/usr/lib/postgresql/*/bin/initdb" >/dev/null; then
    echo "[postgres] server binaries present: $(ls -d /usr/lib/postgresql/*/bin | tr '\n' ' ')"
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "[postgres] no server binaries and no apt-get: install PostgreSQL to share Optuna studies (docs/experiments.md)" >&2
    exit 0
fi
sudo_cmd=""
if [[ "$(id -u)" != 0 ]]; then sudo_cmd="sudo"; fi
# Debian's package starts a cluster as a service where services run; the binaries are what the project needs.
# A failure here does not fail the install: only the shared-study test and PostgreSQL sweeps need it.
if $sudo_cmd apt-get update -qq && $sudo_cmd env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null; then
    echo "[postgres] installed: $(ls -d /usr/lib/postgresql/*/bin | tr '\n' ' ')"
else
    echo "[postgres] could not install Debian's postgresql; SQLite studies still work" >&2
fi
