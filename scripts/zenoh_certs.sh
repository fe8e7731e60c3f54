#!/usr/bin/env bash
# Mutual TLS and access control for cableloop telemetry on a lab network (openssl, EC P-256).
#
#   scripts/zenoh_certs.sh DIR HOST ROBOTS [VIEWERS]      (ZENOH_PORT: default 7447)
#
# ROBOTS, VIEWERS: comma-separated names (robot1,robot2 alice,bob). Writes into DIR:
#   ca.pem, ca.key        a private CA (keep ca.key off the lab machines)
#   HOST.pem/.key         the router's certificate (SAN: HOST, an IP address or DNS name)
#   NAME.pem/.key         one client certificate per robot and viewer (CN = NAME)
#   router.json5          `cableloop telemetry router --zenoh-config`: listens on tls/HOST:PORT only,
#                         clients must present a certificate of this CA; its access control lets the
#                         robot NAME publish, declare queryables and liveliness under cableloop/NAME/**
#                         and nothing else, viewers only subscribe and query; everyone else: nothing
#   NAME.json5            `--zenoh-config` of that robot's processes (run/hil/sim) or viewer (dash, record)
set -euo pipefail
[ $# -ge 3 ] || { echo "usage: $0 DIR HOST ROBOTS [VIEWERS]   (comma-separated names)" >&2; exit 2; }
DIR=$1 HOST=$2 ROBOTS=$3 VIEWERS=${4:-}
PORT=${ZENOH_PORT:-7447}
IFS=, read -ra ROBOT_LIST <<<"$ROBOTS"
VIEWER_LIST=()
[ -z "$VIEWERS" ] || IFS=, read -ra VIEWER_LIST <<<"$VIEWERS"
for n in "${ROBOT_LIST[@]}" "${VIEWER_LIST[@]}"; do
  [[ $n =~ ^[A-Za-z0-9._-]+$ ]] || { echo "$0: name '$n': letters, digits, - _ . only" >&2; exit 2; }
done
[[ $PORT =~ ^[0-9]+$ ]] || { echo "$0: ZENOH_PORT '$PORT': a port number" >&2; exit 2; }
mkdir -p "$DIR"
DIR=$(cd "$DIR" && pwd)
cd "$DIR"
umask 077
if [ ! -f ca.pem ]; then
  openssl req -x509 -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:P-256 -keyout ca.key -out ca.pem \
    -days 825 -subj "/CN=cableloop lab CA" -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
fi
leaf() {  # NAME SAN
  openssl req -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:P-256 -keyout "$1.key" -out "$1.csr" \
    -subj "/CN=$1" 2>/dev/null
  printf 'basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n'\
'subjectAltName=%s\n' "$2" >"$1.ext"
  openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -out "$1.pem" -days 825 \
    -extfile "$1.ext" 2>/dev/null
  rm -f "$1.csr" "$1.ext"
}
if [[ $HOST =~ ^[0-9.]+$ ]]; then san="IP:$HOST"; else san="DNS:$HOST"; fi
leaf "$HOST" "$san"

rules="" policies="" subjects=""
for r in "${ROBOT_LIST[@]}"; do
  rules+="
      { id: \"$r-publish\", permission: \"allow\", flows: [\"ingress\"],
        messages: [\"put\", \"delete\", \"declare_queryable\", \"reply\", \"liveliness_token\"],
        key_exprs: [\"cableloop/$r/**\"] },"
  policies+="
      { rules: [\"$r-publish\", \"robot-serve\"], subjects: [\"$r\"] },"
  subjects+="
      { id: \"$r\", cert_common_names: [\"$r\"] },"
done
if [ ${#VIEWER_LIST[@]} -gt 0 ]; then
  names=$(printf '"%s", ' "${VIEWER_LIST[@]}")
  subjects+="
      { id: \"viewers\", cert_common_names: [${names%, }] },"
  policies+="
      { rules: [\"view-ask\", \"view-receive\"], subjects: [\"viewers\"] },"
fi
cat >router.json5 <<JSON
{
  listen: { endpoints: ["tls/$HOST:$PORT"] },
  scouting: { multicast: { enabled: false }, gossip: { enabled: false } },
  transport: { link: { tls: {
    root_ca_certificate: "$DIR/ca.pem",
    listen_certificate: "$DIR/$HOST.pem",
    listen_private_key: "$DIR/$HOST.key",
    enable_mtls: true,
  } } },
  access_control: {
    enabled: true,
    default_permission: "deny",
    rules: [$rules
      { id: "robot-serve", permission: "allow", flows: ["egress"],
        messages: ["query", "declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
        key_exprs: ["cableloop/**"] },
      { id: "view-ask", permission: "allow", flows: ["ingress"],
        messages: ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"],
        key_exprs: ["cableloop/**"] },
      { id: "view-receive", permission: "allow", flows: ["egress"],
        messages: ["put", "delete", "reply", "liveliness_token"],
        key_exprs: ["cableloop/**"] },
    ],
    subjects: [$subjects
    ],
    policies: [$policies
    ],
  },
}
JSON
for n in "${ROBOT_LIST[@]}" "${VIEWER_LIST[@]}"; do
  leaf "$n" "DNS:$n"
  cat >"$n.json5" <<JSON
{
  connect: { endpoints: ["tls/$HOST:$PORT"] },
  transport: { link: { tls: {
    root_ca_certificate: "$DIR/ca.pem",
    connect_certificate: "$DIR/$n.pem",
    connect_private_key: "$DIR/$n.key",
    enable_mtls: true,
    verify_name_on_connect: true,
  } } },
}
JSON
done
chmod 644 ./*.pem ./*.json5
echo "$DIR: ca.pem, router.json5 (tls/$HOST:$PORT), $HOST.pem; robots: $ROBOTS; viewers: ${VIEWERS:-none}"
