#!/bin/sh
# Without libfsp.a no .elf can be linked, but the board layer can still be checked against the UNO R4
# core's real API: every symbol our objects use (mangled C++ names carry the signatures of FspTimer,
# SerialUSB, SPI, digitalWrite...) must be defined by the core's objects or by the C library of the
# board's multilib (newlib nano, libm, libgcc). Prints one summary line; exit 1 naming what is missing.
#   r4_symbols.sh CROSS "CPU_FLAGS" "OUR_OBJECTS" "CORE_OBJECTS_AND_ARCHIVES"
set -eu
cross=$1 cpu=$2 ours=$3 theirs=$4
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# shellcheck disable=SC2086
"${cross}nm" -u $ours | awk 'NF == 2 { print $2 }' | sort -u > "$tmp/used"
# shellcheck disable=SC2086
"${cross}nm" --defined-only $ours $theirs 2>/dev/null | awk 'NF == 3 { print $3 }' | sort -u > "$tmp/core"
comm -23 "$tmp/used" "$tmp/core" > "$tmp/rest"
: > "$tmp/libc"
for lib in libc_nano.a libm.a libgcc.a; do
  # shellcheck disable=SC2086
  path=$("${cross}gcc" $cpu -print-file-name=$lib)
  [ -f "$path" ] && "${cross}nm" --defined-only "$path" 2>/dev/null | awk 'NF == 3 { print $3 }' >> "$tmp/libc"
done
sort -u "$tmp/libc" -o "$tmp/libc"
comm -23 "$tmp/rest" "$tmp/libc" > "$tmp/missing"
n_used=$(wc -l < "$tmp/used")
n_libc=$(comm -12 "$tmp/rest" "$tmp/libc" | wc -l)
if [ -s "$tmp/missing" ]; then
  echo "r4: our objects use symbols that neither the UNO R4 core nor the C library define:"
  "${cross}c++filt" < "$tmp/missing" | sed 's/^/r4:   /'
  exit 1
fi
echo "r4: API check: all $n_used symbols our objects use are defined by the core's objects" \
     "($((n_used - n_libc))) or the C library ($n_libc: $(tr '\n' ' ' < "$tmp/rest" | sed 's/ $//'))"
