#!/bin/sh
# Make the fleet's TLS material for zenoh mutual TLS (docs/security.md):
#   make-certs.sh OUT_DIR NAME...
# NAME is "coordinator", "operator" or "robot-<id>"; it becomes the certificate's common name, which the
# access_control rules of systemd/tls/*.json5 match. Writes OUT_DIR/ca.pem + ca.key (made once, kept if
# present) and OUT_DIR/NAME.pem + NAME.key for each NAME (remade every run: that is how a certificate is
# rotated). ca.key signs certificates only: keep it off the robots.
set -eu

if [ "$#" -lt 2 ]; then
    echo "usage: $0 OUT_DIR NAME... (NAME: coordinator, operator or robot-<id>)" >&2
    exit 2
fi
out=$1
shift
days_ca=${SF_CA_DAYS:-3650}
days_leaf=${SF_CERT_DAYS:-825}

for name in "$@"; do
    case $name in
        coordinator | operator | robot-[A-Za-z0-9_-]*) ;;
        *) echo "$0: $name: use coordinator, operator or robot-<id>" >&2; exit 2 ;;
    esac
done

mkdir -p "$out"
umask 077

if [ ! -f "$out/ca.pem" ]; then
    openssl req -x509 -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
        -keyout "$out/ca.key" -out "$out/ca.pem" -days "$days_ca" -subj "/CN=socialfollow fleet CA" \
        -addext "basicConstraints=critical,CA:TRUE,pathlen:0" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
    echo "made $out/ca.pem"
fi

ext=$(mktemp)
trap 'rm -f "$ext" "$out"/*.csr' EXIT
for name in "$@"; do
    # Every process both listens and connects (peer mesh), so one certificate serves as TLS server and
    # client. The name goes into subjectAltName too, because rustls rejects leaf certificates without one.
    printf '%s\n' "basicConstraints=critical,CA:FALSE" "keyUsage=critical,digitalSignature" \
        "extendedKeyUsage=serverAuth,clientAuth" "subjectAltName=DNS:$name" > "$ext"
    openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
        -keyout "$out/$name.key" -out "$out/$name.csr" -subj "/CN=$name" 2>/dev/null
    openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
        -set_serial "0x$(openssl rand -hex 16)" -days "$days_leaf" -extfile "$ext" \
        -out "$out/$name.pem" 2>/dev/null
    echo "made $out/$name.pem (CN=$name)"
done
