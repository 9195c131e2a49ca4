#!/usr/bin/env bash
# CI: Debian's PostgreSQL server binaries for the clinic database's tests on a real server
# (tests/clinic/test_postgres.py starts a throwaway server of its own with initdb and pg_ctl, on
# 127.0.0.1 and a free port, as an unprivileged user; tests/_postgres.py). Only the binaries are
# wanted: no cluster is created or started by the package (create_main_cluster = false is set
# between postgresql-common and the server package, as the package's own configuration allows).
set -euo pipefail
found() {
    command -v initdb >/dev/null 2>&1 && command -v pg_ctl >/dev/null 2>&1 && return 0
    compgen -G "/usr/lib/postgresql/*/bin/initdb" >/dev/null
}
if found; then
    ls -d /usr/lib/postgresql/*/bin 2>/dev/null || command -v initdb
    exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    SUDO="sudo"
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update
$SUDO apt-get install -y postgresql-common
$SUDO sed -ri 's/^#?[[:space:]]*create_main_cluster[[:space:]]*=.*/create_main_cluster = false/' \
    /etc/postgresql-common/createcluster.conf
$SUDO apt-get install -y postgresql
found
ls -d /usr/lib/postgresql/*/bin
