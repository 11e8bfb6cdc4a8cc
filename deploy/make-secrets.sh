#!/usr/bin/env bash
# Make the secrets docker-compose.yml reads (compose `secrets:`), once per site, in
# deploy/secrets/: the database password and the zenoh router's TLS certificate, signed by
# a site CA made here (robots get site-ca.pem). Keeps what exists. A site with its own PKI
# puts its files under the same names instead.
#   deploy/make-secrets.sh [ROUTER_HOSTNAME]    (default: the machine's name)
set -euo pipefail
cd "$(dirname "$0")/secrets"
umask 077
host=${1:-$(hostname -f 2>/dev/null || hostname)}
[ -s postgres_password ] || openssl rand -hex 24 > postgres_password
if [ ! -s zenoh_tls_cert ]; then
  [ -s site-ca.pem ] || openssl req -x509 -newkey rsa:3072 -nodes -days 3650 \
    -keyout site-ca.key -out site-ca.pem -subj "/CN=fleet-broker site CA" 2>/dev/null
  openssl req -newkey rsa:3072 -nodes -keyout zenoh_tls_key -out router.csr \
    -subj "/CN=$host" 2>/dev/null
  printf 'subjectAltName=DNS:%s,DNS:zenoh-router,DNS:localhost\n' "$host" > router.ext
  openssl x509 -req -in router.csr -CA site-ca.pem -CAkey site-ca.key -CAcreateserial \
    -days 825 -extfile router.ext -out zenoh_tls_cert 2>/dev/null
  rm -f router.csr router.ext
fi
# read inside the containers by their unprivileged users: the files readable, the folder not
chmod 0644 postgres_password zenoh_tls_cert zenoh_tls_key site-ca.pem
chmod 0700 .
echo "secrets in $(pwd): postgres_password, zenoh_tls_cert, zenoh_tls_key; robots trust site-ca.pem" >&2
