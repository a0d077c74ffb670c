#!/bin/sh
# Make the lab's certificate authority, one certificate per host, and the router's
# configuration with per-certificate access rules, for mutual TLS with
# zenoh-tls-router.json5 and zenoh-tls-client.json5 (docs/security.md).
#
#   deploy/make-lab-certs.sh OUT_DIR ROUTER_NAMES CN [CN ...]
#
# OUT_DIR       where everything goes; OUT_DIR/ca.key is the CA's private key: keep it
#               off the lab hosts. An existing OUT_DIR/ca.pem and ca.key are reused, so
#               running the script again adds hosts under the same CA.
# ROUTER_NAMES  the router's hostnames and addresses, comma-separated, exactly as the
#               clients' endpoints name it (tls/ROUTER_HOST:7447), e.g. router.lab,192.168.10.2
# CN            one common name per client host; the router's access rules grant by it:
#               agent-N (robot N's agent only), epuck-bridge, mocap-bridge, supervisor,
#               sim, observer or observer-NAME
#
# For each host it writes OUT_DIR/NAME/{ca.pem,host.pem,host.key} (NAME is "router" or the
# CN): copy that folder to /etc/swarm-search/tls/ on the host. DAYS (default 365) sets how
# long host certificates are valid, CA_DAYS (default 3650) the CA's.
#
# Then, with python3, it writes OUT_DIR/router/zenoh-tls-router.json5 for every CN issued
# into OUT_DIR so far (deploy/make-router-config.py --certs OUT_DIR): install it as
# /etc/swarm-search/zenoh-tls-router.json5 on the router host. It listens on the first
# address of ROUTER_NAMES (else its first name) and grants rights in the namespace
# SWARM_NAMESPACE (default lab), the bridges for the robots of the agent-N certificates
# unless EPUCK_ROBOTS or MOCAP_ROBOTS (e.g. 0-3 or 0,2) say otherwise.
set -eu

if [ $# -lt 2 ]; then
    awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "$0" >&2
    exit 2
fi
out=$1
router_names=$2
shift 2
days=${DAYS:-365}
ca_days=${CA_DAYS:-3650}
umask 077
mkdir -p "$out"

new_key() {
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null
}

if [ ! -f "$out/ca.pem" ] || [ ! -f "$out/ca.key" ]; then
    new_key "$out/ca.key"
    openssl req -x509 -new -key "$out/ca.key" -subj "/CN=swarm-search lab CA" \
        -days "$ca_days" -sha256 -out "$out/ca.pem" \
        -addext "basicConstraints=critical,CA:TRUE" \
        -addext "keyUsage=critical,keyCertSign,cRLSign"
    echo "made the lab CA: $out/ca.pem (keep $out/ca.key safe and off the lab hosts)"
fi

# issue NAME CN SUBJECT_ALT_NAMES: a key and a certificate signed by the CA, in OUT_DIR/NAME.
issue() {
    dir=$out/$1
    mkdir -p "$dir"
    new_key "$dir/host.key"
    ext=$dir/.ext
    {
        echo "basicConstraints=critical,CA:FALSE"
        echo "keyUsage=critical,digitalSignature"
        echo "extendedKeyUsage=serverAuth,clientAuth"
        echo "subjectAltName=$3"
    } > "$ext"
    openssl req -new -key "$dir/host.key" -subj "/CN=$2" -out "$dir/host.csr"
    openssl x509 -req -in "$dir/host.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
        -CAcreateserial -CAserial "$out/ca.srl" -days "$days" -sha256 -extfile "$ext" \
        -out "$dir/host.pem" 2>/dev/null
    rm -f "$dir/host.csr" "$ext"
    cp "$out/ca.pem" "$dir/ca.pem"
    chmod 644 "$dir/host.pem" "$dir/ca.pem"
    echo "$1: $dir/host.pem (CN=$2, $3)"
}

# The router's names go into its subjectAltName: IP addresses as IP:, the rest as DNS:.
alt=""
listen=""
first_name=""
old_ifs=$IFS
IFS=,
for name in $router_names; do
    case $name in
        *[!0-9.]*) entry="DNS:$name" ;;
        *) entry="IP:$name"; listen=${listen:-$name} ;;
    esac
    first_name=${first_name:-$name}
    alt=${alt:+$alt,}$entry
done
IFS=$old_ifs
issue router router "$alt"

for cn in "$@"; do
    case $cn in
        router | "" | */* | .*) echo "make-lab-certs.sh: $cn is not a host name for a client" >&2; exit 2 ;;
    esac
    issue "$cn" "$cn" "DNS:$cn"
done

# The router's rules, for every CN issued so far (this run's and earlier ones).
if command -v python3 >/dev/null 2>&1; then
    set -- --certs "$out" --namespace "${SWARM_NAMESPACE:-lab}" --listen "${listen:-$first_name}" \
        --out "$out/router/zenoh-tls-router.json5"
    [ -n "${EPUCK_ROBOTS:-}" ] && set -- "$@" --epuck-robots "$EPUCK_ROBOTS"
    [ -n "${MOCAP_ROBOTS:-}" ] && set -- "$@" --mocap-robots "$MOCAP_ROBOTS"
    python3 "$(dirname "$0")/make-router-config.py" "$@"
    chmod 644 "$out/router/zenoh-tls-router.json5"
    echo "router rules: $out/router/zenoh-tls-router.json5 (install as /etc/swarm-search/zenoh-tls-router.json5)"
else
    echo "no python3: make the router's rules with deploy/make-router-config.py --certs $out" >&2
fi
