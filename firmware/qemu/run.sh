#!/usr/bin/env bash
# Boots the firmware under QEMU 7.2's netduinoplus2 (STM32F405).
#
#   firmware/qemu/run.sh [ELF] [LINK] [LOG]
#
# ELF   the firmware (default: firmware/target/thumbv7em-none-eabihf/release/fes-firmware)
# LINK  USART1, the link: `pty` (QEMU prints the /dev/pts path it chose on stderr) or the path of
#       a unix socket QEMU listens on; with a socket the CPU starts only once a host has
#       connected, so no Reading is lost (default: pty)
# LOG   USART2, the event log, written to this file (default: target/qemu/events.jsonl)
#
# QEMU must have been fetched first (firmware/qemu/fetch.sh; exit 77 from it means "cannot here").
# QEMU is not real time: its SysTick counts host time and drops ticks under load, so judge a run
# by the board's own ticks and times (Reading seq, t_board_us, the event log), never by wall time.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
elf="${1:-$root/firmware/target/thumbv7em-none-eabihf/release/fes-firmware}"
link="${2:-pty}"
log="${3:-$root/target/qemu/events.jsonl}"
qemu="$root/target/qemu/qemu-system-arm"

[[ -x "$qemu" ]] || { echo "no QEMU at $qemu: run firmware/qemu/fetch.sh first" >&2; exit 2; }
[[ -f "$elf" ]] || { echo "no firmware at $elf: cd firmware && cargo build --release" >&2; exit 2; }
mkdir -p "$(dirname "$log")"

if [[ "$link" == pty ]]; then
    link_args=(-serial pty)
else
    link_args=(-chardev "socket,id=link,path=$link,server=on,wait=on" -serial chardev:link)
fi
exec "$qemu" -M netduinoplus2 -nographic -monitor none -kernel "$elf" \
    "${link_args[@]}" -serial "file:$log"
