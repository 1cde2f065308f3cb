#!/usr/bin/env bash
# Start a PostgreSQL server for the sweep tests (Debian packages; installed when missing) and print its URL.
# Idempotent: an existing cluster, role and database are reused. Needs root (CI machines are).
set -euo pipefail
if ! command -v pg_lsclusters >/dev/null 2>&1; then
    apt-get update -qq >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >&2
fi
version=$(ls /usr/lib/postgresql | sort -n | tail -1)
if ! pg_lsclusters --no-header | grep -q "^$version *main"; then
    pg_createcluster "$version" main >&2
fi
pg_ctlcluster "$version" main start >&2 2>/dev/null || true
for _ in $(seq 1 30); do
    su postgres -c "pg_isready -q" && break
    sleep 1
done
su postgres -c "psql -tAc \"SELECT 1 FROM pg_roles WHERE rolname='sb3_ertsq'\"" | grep -q 1 \
    || su postgres -c "psql -qc \"CREATE ROLE sb3_ertsq LOGIN PASSWORD 'sb3_ertsq'\"" >&2
# CREATEDB: the sweep tests make a fresh database for each run of the schema race (and drop it)
su postgres -c "psql -qc \"ALTER ROLE sb3_ertsq CREATEDB\"" >&2
su postgres -c "psql -tAc \"SELECT 1 FROM pg_database WHERE datname='sb3_ertsq_test'\"" | grep -q 1 \
    || su postgres -c "createdb -O sb3_ertsq sb3_ertsq_test" >&2
echo "postgresql://sb3_ertsq:sb3_ertsq@localhost/sb3_ertsq_test"
