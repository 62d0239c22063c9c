#!/usr/bin/env bash
# Makes the Dockerfile's base image here, for machines that cannot reach Docker Hub: Debian from
# this machine's own apt source (debootstrap --variant=minbase, the release this machine runs)
# plus the CPython 3.10 the project already uses (scripts/find_python.sh), copied to /usr/local,
# and this machine's CA bundle (so that pip in the build trusts what this machine trusts).
# Imported as $TAG (default bangbang-base:local); a second image, $TAG-dev, adds the C compiler
# for the loopback library's build stage. Then build the image with
#
#   docker build -f docker/Dockerfile --network host \
#       --build-arg BASE=bangbang-base:local --build-arg BUILD_BASE=bangbang-base:local-dev \
#       --build-arg PIP_CERT=/etc/ssl/certs/ca-certificates.crt -t bangbang-acme .
#
# (docker/compose_test.sh does all of it). Needs root, debootstrap and a running Docker daemon.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
TAG=${TAG:-bangbang-base:local}

. scripts/find_python.sh
PY=$(find_python) || { echo "make_local_base: no CPython 3.10 with a shared libpython found" \
    "(see scripts/setup_env.sh)" >&2; exit 1; }
PREFIX=$("$PY" -c 'import sys; print(sys.base_prefix)')
. /etc/os-release
suite=${SUITE:-$VERSION_CODENAME}
# The first apt source of this machine that serves that release's main component.
mirror=${MIRROR:-$(apt-get indextargets --format '$(REPO_URI) $(CODENAME) $(COMPONENT)' \
    | awk -v s="$suite" '$2 == s && $3 == "main" {print $1; exit}')}
[ -n "$mirror" ] || { echo "make_local_base: no apt source for $suite main; set MIRROR" >&2; exit 1; }

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
root="$work/rootfs"
# The shared libraries that CPython's extension modules link (no Tk), the renderer libraries
# dm_control loads at import, and the CA certificates.
debootstrap --variant=minbase \
    --include=ca-certificates,libbz2-1.0,libcrypt1,libexpat1,libffi8,libgssapi-krb5-2,liblzma5,libncursesw6,libnsl2,libreadline8,libsqlite3-0,libssl3,libtirpc3,libuuid1,zlib1g,libegl1,libgl1 \
    "$suite" "$root" "$mirror" > "$work/debootstrap.log" 2>&1 \
  || { tail -20 "$work/debootstrap.log" >&2; exit 1; }
# CPython at /usr/local, without what was pip-installed into it besides pip and setuptools
# (with its pkg_resources and distutils shim: dm-acme is an sdist that setup.py builds).
tar -C "$PREFIX" --exclude='lib/python3.10/site-packages/*' -cf - . | tar -C "$root/usr/local" -xf -
for package in pip setuptools pkg_resources _distutils_hack distutils-precedence.pth; do
  cp -a "$PREFIX"/lib/python3.10/site-packages/"$package"* "$root/usr/local/lib/python3.10/site-packages/"
done
ln -sf python3.10 "$root/usr/local/bin/python"
ln -sf python3.10 "$root/usr/local/bin/python3"
chroot "$root" ldconfig
chroot "$root" /usr/local/bin/python3.10 -c 'import ssl, sqlite3, ctypes, lzma, bz2; print("python ok")'
cp /etc/ssl/certs/ca-certificates.crt "$root/etc/ssl/certs/ca-certificates.crt"
rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
tar -C "$root" -c . | docker import --change 'ENV PATH=/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'CMD ["python3"]' - "$TAG" >/dev/null
echo "make_local_base: $TAG ($suite from $mirror, Python from $PREFIX)"

# The build stage's image: the same, with a C compiler.
printf 'FROM %s\nRUN apt-get update -q && apt-get install -y -q --no-install-recommends gcc libc6-dev >/dev/null && rm -rf /var/lib/apt/lists/*\n' \
    "$TAG" | docker build --network host -q -t "$TAG-dev" - >/dev/null
echo "make_local_base: $TAG-dev (with gcc)"
