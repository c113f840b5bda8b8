#!/usr/bin/env bash
# Install (or uninstall) coopland as systemd services on a Raspberry Pi-class computer.
#
#   sudo deploy/install.sh --role uav            # the companion, on each UAV
#   sudo deploy/install.sh --role rover          # the rover daemon (+ can0 via systemd-networkd)
#   sudo deploy/install.sh --uninstall           # remove everything it installed
#
# Options:
#   --role uav|rover|both   which service(s) to enable (without it: install, enable nothing)
#   --root DIR              install into DIR instead of / (staging an image, tests); the venv
#                           is not relocatable, so a staged venv only runs at DIR
#   --no-enable             install the units but do not enable them
#   --keep-config           with --uninstall: leave /etc/coopland in place
#   --python PY             the Python (3.11, 3.12 or 3.13) to build the venv with (default: the
#                           system's python3 if it is one of those, else python3.13 ... python3.11)
#   --system-site-packages  let the venv see apt's Python packages (python3-picamera2 for a Pi
#                           camera module); the venv's own pins still come first
#   --uav-ids "1 2"         with --role rover: the UAVs whose link keys are made (default "1 2")
#   --pip-args "ARGS"       extra arguments for pip, e.g. "--no-index --find-links wheels/" for an
#                           offline install from wheels fetched on another machine (the tests use
#                           "--no-deps --no-index --no-build-isolation": only coopland itself)
#
# Safe to run twice: the user, venv and units are updated in place; the configs in
# /etc/coopland (rover.toml, companion.toml, keys/) are never overwritten, the examples in
# /etc/coopland/examples always are. Every directory it creates is listed in
# /opt/coopland/installed-dirs, so --uninstall removes exactly what it added and nothing else.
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
venv_args=()
uav_ids="1 2"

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
        --system-site-packages) venv_args+=(--system-site-packages); shift ;;
        --uav-ids) uav_ids="${2:?--uav-ids needs ids, e.g. \"1 2\"}"; shift 2 ;;
        -h|--help) sed -n '2,26p' "$0"; exit 0 ;;
        *) die "unknown option '$1' (see --help)" ;;
    esac
done
case "$role" in ""|uav|rover|both) ;; *) die "--role must be uav, rover or both, not '$role'" ;; esac
[ -d "$root" ] || die "--root '$root' is not a directory"
root="$(cd "$root" && pwd)"
[ "$(id -u)" -eq 0 ] || die "must run as root (it creates a system user and installs units)"
for tool in systemctl systemd-sysusers userdel groupdel; do
    command -v "$tool" >/dev/null || die "'$tool' not found (apt install systemd passwd)"
done

prefix="$root/opt/coopland"
manifest="$prefix/installed-dirs"
etc_dir="$root/etc/coopland"
unit_dir="$root/etc/systemd/system"
network_dir="$root/etc/systemd/network"
sysusers_dir="$root/usr/lib/sysusers.d"
units=(coopland-companion.service coopland-rover.service)
network_file=80-coopland-can0.network
account_files=(passwd- group- shadow- gshadow- .pwd.lock)
networkd_units=(systemd-networkd.service systemd-networkd.socket systemd-network-generator.service
    systemd-networkd-wait-online.service)

systemctl_root() {
    if [ "$root" = "/" ]; then systemctl "$@"; else systemctl --root="$root" "$@"; fi
}

# Directories this script created, recorded once each (deepest last) so uninstall can remove
# them again, and only them: /etc/systemd/network may well have existed, empty, before us.
pending_dirs=()
make_dir() {
    local dir="$1" missing=()
    while [ ! -d "$dir" ]; do missing=("$dir" "${missing[@]}"); dir="$(dirname "$dir")"; done
    [ ${#missing[@]} -eq 0 ] && return 0
    install -d -m 0755 "${missing[@]}"
    pending_dirs+=("${missing[@]}")
}
record_dirs() {
    local dir
    for dir in "${pending_dirs[@]}" "$@"; do
        grep -qxF "$dir" "$manifest" 2>/dev/null || printf '%s\n' "$dir" >>"$manifest"
    done
    pending_dirs=()
}
# systemctl enable creates *.wants directories of its own: record the ones that are new.
dirs_under() { find "$1" -type d 2>/dev/null | sort; }

# The shadow tools and systemd-sysusers back up /etc/passwd etc. as passwd-, ... and lock with
# .pwd.lock; a real system has those already, a fresh staging root does not: remove only the
# ones a step created.
without_new_backups() {
    local file existed=()
    for file in "${account_files[@]}"; do
        if [ -e "$root/etc/$file" ]; then existed+=("$file"); fi
    done
    "$@"
    for file in "${account_files[@]}"; do
        case " ${existed[*]} " in *" $file "*) ;; *) rm -f "$root/etc/$file" ;; esac
    done
}

uninstall_all() {
    local unit dir ours=()
    for unit in "${units[@]}"; do
        if [ -e "$unit_dir/$unit" ]; then
            if [ "$root" = "/" ]; then systemctl stop "$unit" 2>/dev/null || true; fi
            systemctl_root disable "$unit" >/dev/null 2>&1 || true
            rm -f "$unit_dir/$unit"
        fi
    done
    # Only the networkd units this script enabled (listed in installed-units), never others.
    if [ -s "$prefix/installed-units" ]; then
        mapfile -t ours <"$prefix/installed-units"
        systemctl_root disable "${ours[@]}" >/dev/null 2>&1 || true
    fi
    rm -f "$network_dir/$network_file" "$sysusers_dir/coopland.conf"
    if [ "$keep_config" -eq 0 ]; then rm -rf "$etc_dir"; fi
    rm -rf "$root/var/lib/coopland" "$root/var/log/coopland"
    if grep -q '^coopland:' "$root/etc/passwd" 2>/dev/null; then
        without_new_backups userdel --root "$root" coopland
    fi
    if grep -q '^coopland:' "$root/etc/group" 2>/dev/null; then
        without_new_backups groupdel --root "$root" coopland
    fi
    local created=()
    if [ -f "$manifest" ]; then mapfile -t created <"$manifest"; fi
    rm -rf "$prefix"
    # Deepest first; a directory someone else has since put files into stays.
    for ((i = ${#created[@]} - 1; i >= 0; i--)); do
        dir="${created[$i]}"
        case "$dir" in "$root"/*) ;; *) continue ;; esac  # only ever inside the root
        if [ "$keep_config" -eq 1 ] && [ "$dir" = "$etc_dir" ]; then continue; fi
        rmdir "$dir" 2>/dev/null || true
    done
    if [ "$root" = "/" ]; then systemctl daemon-reload || true; fi
    say "uninstalled from $root"
}

if [ "$uninstall" -eq 1 ]; then
    uninstall_all
    exit 0
fi

supported_python() { "$1" -c 'import sys; sys.exit(not (3, 11) <= sys.version_info[:2] <= (3, 13))'; }
if [ -z "$python_bin" ]; then
    for candidate in python3 python3.13 python3.12 python3.11; do
        candidate="$(command -v "$candidate" || true)"
        if [ -n "$candidate" ] && supported_python "$candidate" 2>/dev/null; then
            python_bin="$candidate"
            break
        fi
    done
fi
[ -n "$python_bin" ] || die "no Python 3.11-3.13 found (apt install python3 python3-venv)"
supported_python "$python_bin" \
    || die "$python_bin is Python $("$python_bin" -c 'import sys; print(sys.version.split()[0])'), not 3.11-3.13"
"$python_bin" -c 'import ensurepip, venv' 2>/dev/null \
    || die "$python_bin cannot make a venv with pip (apt install python3-venv)"

make_dir "$prefix"
record_dirs

say "user and group 'coopland'"
make_dir "$sysusers_dir"
make_dir "$root/etc"
record_dirs
install -m 0644 "$here/sysusers.d/coopland.conf" "$sysusers_dir/coopland.conf"
if [ "$root" = "/" ]; then
    systemd-sysusers "$sysusers_dir/coopland.conf"
else
    without_new_backups systemd-sysusers --root="$root" "$sysusers_dir/coopland.conf"
fi

# By number: in a staged root the group exists only in $root/etc/group, not the host's.
gid="$(awk -F: '$1 == "coopland" { print $3 }' "$root/etc/group")"
[ -n "$gid" ] || die "systemd-sysusers did not create the group 'coopland' in $root/etc/group"

say "virtual environment in $prefix/venv (pinned dependencies)"
# Again over an existing venv: --system-site-packages is switched on or off in place.
"$python_bin" -m venv "${venv_args[@]}" "$prefix/venv"
# shellcheck disable=SC2086  # pip_args is a list of words on purpose
"$prefix/venv/bin/python" -m pip install --quiet --disable-pip-version-check $pip_args \
    "$source_dir"
install -m 0644 "$source_dir/README.md" "$prefix/README.md"
if [ -f "$source_dir/docs/raspberry-pi.md" ]; then
    install -m 0644 "$source_dir/docs/raspberry-pi.md" "$prefix/raspberry-pi.md"
fi

say "units, network file and configs in $root/etc"
make_dir "$unit_dir"
make_dir "$network_dir"
make_dir "$etc_dir/examples"
record_dirs
for unit in "${units[@]}"; do
    install -m 0644 "$here/systemd/$unit" "$unit_dir/$unit"
done
install -m 0644 "$here/network/$network_file" "$network_dir/$network_file"
# The example configs ship inside the packages (companion/examples, rover_link/examples):
# taken from the venv just installed, so /etc/coopland/examples is what this venv validates.
mapfile -t example_dirs < <("$prefix/venv/bin/python" -c '
import importlib.resources
for package in ("companion", "rover_link"):
    print(importlib.resources.files(package) / "examples")')
[ ${#example_dirs[@]} -eq 2 ] || die "the installed venv has no example configs (broken install?)"
for dir in "${example_dirs[@]}"; do
    for example in "$dir"/*.toml; do
        [ -e "$example" ] || continue
        install -m 0644 "$example" "$etc_dir/examples/$(basename "$example")"
    done
done
# The live configs: made once from the field example, then the operator's to edit.
for service in rover companion; do
    default="$etc_dir/examples/$service-field.toml"
    if [ ! -e "$default" ]; then
        default="$(find "$etc_dir/examples" -maxdepth 1 -name "$service-*.toml" \
            ! -name '*emulator*' | sort | head -n 1)"
    fi
    if [ -n "$default" ] && [ ! -e "$etc_dir/$service.toml" ]; then
        install -m 0640 -g "$gid" "$default" "$etc_dir/$service.toml"
        say "created $etc_dir/$service.toml from $(basename "$default"): edit it"
    fi
done
# The link's keys (README, Security): every device its own. On the rover (made once here):
# rover.key (its signing key, never leaves it), rover.pub and uav-<id>.key for each UAV; copy
# rover.pub and uav-<id>.key to /etc/coopland/keys/ on UAV <id>. Owned by the service user, 0600.
uid="$(awk -F: '$1 == "coopland" { print $3 }' "$root/etc/passwd")"
make_dir "$etc_dir/keys"
record_dirs
chgrp "$gid" "$etc_dir/keys"
chmod 0750 "$etc_dir/keys"
if [ "$role" = "rover" ] || [ "$role" = "both" ]; then
    if [ ! -e "$etc_dir/keys/rover.key" ]; then
        # shellcheck disable=SC2086  # uav_ids is a list of words on purpose
        "$prefix/venv/bin/rover-link" keygen --dir "$etc_dir/keys" --rover --uav $uav_ids >/dev/null
        chown "$uid:$gid" "$etc_dir/keys"/*
        say "created the link keys in $etc_dir/keys: give UAV N rover.pub and uav-N.key"
    fi
elif [ ! -e "$etc_dir/keys/rover.pub" ]; then
    say "copy rover.pub and uav-N.key from the rover's /etc/coopland/keys/ to $etc_dir/keys/"
fi

if [ "$enable" -eq 1 ] && [ -n "$role" ]; then
    case "$role" in
        uav) selected=(coopland-companion.service) ;;
        rover) selected=(coopland-rover.service) ;;
        both) selected=("${units[@]}") ;;
    esac
    before="$(dirs_under "$unit_dir")"
    systemctl_root enable "${selected[@]}" >/dev/null
    say "enabled ${selected[*]}"
    # can0 is brought up by systemd-networkd; Raspberry Pi OS runs NetworkManager instead,
    # which leaves can0 alone, so networkd is enabled for can0 only, without its
    # wait-online service (it would wait for links NetworkManager owns and stall the boot).
    if [ "$role" != "uav" ] && [ -e "$root/usr/lib/systemd/system/systemd-networkd.service" ] \
        && ! systemctl_root is-enabled --quiet systemd-networkd.service 2>/dev/null; then
        was_enabled=()
        for unit in "${networkd_units[@]}"; do
            if systemctl_root is-enabled --quiet "$unit" 2>/dev/null; then was_enabled+=("$unit"); fi
        done
        systemctl_root enable systemd-networkd.service systemd-networkd.socket >/dev/null 2>&1
        case " ${was_enabled[*]} " in
            *" systemd-networkd-wait-online.service "*) ;;
            *) systemctl_root disable systemd-networkd-wait-online.service >/dev/null 2>&1 || true ;;
        esac
        for unit in "${networkd_units[@]}"; do
            case " ${was_enabled[*]} " in *" $unit "*) continue ;; esac
            if systemctl_root is-enabled --quiet "$unit" 2>/dev/null; then
                echo "$unit" >>"$prefix/installed-units"
            fi
        done
        say "enabled systemd-networkd (for can0)"
    fi
    mapfile -t new_dirs < <(comm -13 <(printf '%s\n' "$before") <(dirs_under "$unit_dir"))
    record_dirs "${new_dirs[@]}"
fi
if [ "$root" = "/" ]; then
    systemctl daemon-reload
    say "edit /etc/coopland/*.toml, check with 'rover-link check-config --config ...' or"
    say "'companion check-config --config ...', then 'systemctl start ${units[0]}' (UAV)"
    say "or '${units[1]}' (rover); logs: journalctl -u ${units[1]} -f"
fi
say "installed into $root"
