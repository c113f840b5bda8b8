#!/usr/bin/env bash
# Install (or uninstall) coopland as systemd services on a Raspberry Pi-class computer.
#
#   sudo deploy/install.sh --role uav            # the companion, on each UAV
#   sudo deploy/install.sh --role rover          # the rover daemon (+ can0 via networkd)
#   sudo deploy/install.sh --uninstall           # remove everything it installed
#
# Options:
#   --role uav|rover|both   which service(s) to enable (default: both installed, none enabled
#                           unless a role is given)
#   --root DIR              install into DIR instead of / (staging an image, tests); the venv
#                           is not relocatable, so a staged venv only runs at DIR
#   --no-enable             install the units but do not enable them
#   --keep-config           with --uninstall: leave /etc/coopland in place
#   --python PY             the Python 3.11 to build the venv with (default python3.11 or python3)
#   --pip-args "ARGS"       extra arguments for pip (e.g. "--no-index --find-links wheels/")
#
# Safe to run twice: the user, venv and units are updated in place, and the configs in
# /etc/coopland are never overwritten (new defaults land next to them as *.toml.example).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source_dir="$(cd "$here/.." && pwd)"
root="/"
role=""
enable=1
uninstall=0
keep_config=0
python_bin=""
pip_args=""

die() { echo "install.sh: $*" >&2; exit 2; }
say() { echo "coopland: $*"; }

while [ $# -gt 0 ]; do
    case "$1" in
        --root) root="${2:?--root needs a directory}"; shift 2 ;;
        --role) role="${2:?--role needs uav, rover or both}"; shift 2 ;;
        --no-enable) enable=0; shift ;;
        --uninstall) uninstall=1; shift ;;
        --keep-config) keep_config=1; shift ;;
        --python) python_bin="${2:?--python needs an interpreter}"; shift 2 ;;
        --pip-args) pip_args="${2-}"; shift 2 ;;
        -h|--help) sed -n '2,21p' "$0"; exit 0 ;;
        *) die "unknown option '$1' (see --help)" ;;
    esac
done
case "$role" in ""|uav|rover|both) ;; *) die "--role must be uav, rover or both, not '$role'" ;; esac
[ -d "$root" ] || die "--root '$root' is not a directory"
root="$(cd "$root" && pwd)"
[ "$(id -u)" -eq 0 ] || die "must run as root (it creates a system user and installs units)"

prefix="$root/opt/coopland"
etc_dir="$root/etc/coopland"
unit_dir="$root/etc/systemd/system"
network_dir="$root/etc/systemd/network"
sysusers_dir="$root/usr/lib/sysusers.d"
units=(coopland-companion.service coopland-rover.service)
network_file=80-coopland-can0.network

systemctl_root() {
    if [ "$root" = "/" ]; then systemctl "$@"; else systemctl --root="$root" "$@"; fi
}

uninstall_all() {
    for unit in "${units[@]}"; do
        if [ -e "$unit_dir/$unit" ]; then
            if [ "$root" = "/" ]; then systemctl stop "$unit" 2>/dev/null || true; fi
            systemctl_root disable "$unit" >/dev/null 2>&1 || true
            rm -f "$unit_dir/$unit"
        fi
    done
    rm -f "$network_dir/$network_file" "$sysusers_dir/coopland.conf"
    rm -rf "$prefix"
    if [ "$keep_config" -eq 0 ]; then rm -rf "$etc_dir"; fi
    rm -rf "$root/var/lib/coopland" "$root/var/log/coopland"
    if grep -q '^coopland:' "$root/etc/passwd" 2>/dev/null; then
        userdel --root "$root" coopland
    fi
    if grep -q '^coopland:' "$root/etc/group" 2>/dev/null; then
        groupdel --root "$root" coopland
    fi
    for dir in "$unit_dir" "$network_dir" "$sysusers_dir" "$root/opt"; do
        rmdir --ignore-fail-on-non-empty "$dir" 2>/dev/null || true
    done
    if [ "$root" = "/" ]; then systemctl daemon-reload || true; fi
    say "uninstalled from $root"
}

if [ "$uninstall" -eq 1 ]; then
    uninstall_all
    exit 0
fi

if [ -z "$python_bin" ]; then
    python_bin="$(command -v python3.11 || command -v python3 || true)"
fi
[ -n "$python_bin" ] || die "no python3 found (need Python 3.11: apt install python3 python3-venv)"
"$python_bin" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
    || die "$python_bin is not Python 3.11"

say "user and group 'coopland'"
install -d -m 0755 "$sysusers_dir" "$root/etc"
install -m 0644 "$here/sysusers.d/coopland.conf" "$sysusers_dir/coopland.conf"
if [ "$root" = "/" ]; then
    systemd-sysusers "$sysusers_dir/coopland.conf"
else
    systemd-sysusers --root="$root" "$sysusers_dir/coopland.conf"
fi

say "virtual environment in $prefix/venv (pinned dependencies)"
install -d -m 0755 "$prefix"
if [ ! -x "$prefix/venv/bin/python" ]; then
    "$python_bin" -m venv "$prefix/venv"
fi
# shellcheck disable=SC2086  # pip_args is a list of words on purpose
"$prefix/venv/bin/python" -m pip install --quiet --disable-pip-version-check $pip_args \
    "$source_dir"
install -m 0644 "$source_dir/README.md" "$prefix/README.md"

say "units, network file and configs"
install -d -m 0755 "$unit_dir" "$network_dir" "$etc_dir"
for unit in "${units[@]}"; do
    install -m 0644 "$here/systemd/$unit" "$unit_dir/$unit"
done
install -m 0644 "$here/network/$network_file" "$network_dir/$network_file"
for example in "$here"/etc/*.toml; do
    [ -e "$example" ] || continue
    name="$(basename "$example")"
    install -m 0644 "$example" "$etc_dir/$name.example"
    if [ ! -e "$etc_dir/$name" ]; then
        install -m 0640 -g coopland "$example" "$etc_dir/$name" 2>/dev/null \
            || install -m 0640 "$example" "$etc_dir/$name"
    fi
done

if [ "$enable" -eq 1 ] && [ -n "$role" ]; then
    case "$role" in
        uav) selected=(coopland-companion.service) ;;
        rover) selected=(coopland-rover.service) ;;
        both) selected=("${units[@]}") ;;
    esac
    systemctl_root enable "${selected[@]}" >/dev/null
    say "enabled ${selected[*]}"
fi
if [ "$root" = "/" ]; then
    systemctl daemon-reload
    say "edit /etc/coopland/*.toml, check with 'companion check-config --config ...', then"
    say "'systemctl start ${units[0]}' (UAV) or '${units[1]}' (rover); logs: journalctl -u ..."
fi
say "installed into $root"
