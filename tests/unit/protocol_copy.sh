#!/bin/bash
# protocol_copy.sh COPY CONTRACT - the repository's copy of the contract
# (proto/PROTOCOL.md) is, below its note and one blank line, the contract
# (../shared/spec/PROTOCOL-v1.md beside the source tree) byte for byte.
# Where the contract is absent (a clone on its own) the test is skipped
# (exit 77), or fails with CVR_REQUIRE_DATA set (CI has ../shared).
copy=$1 contract=$2
if [ ! -f "$contract" ]; then
    if [ -n "${CVR_REQUIRE_DATA:-}" ] && [ "$CVR_REQUIRE_DATA" != 0 ]; then
        echo "FAIL no contract at $contract, and CVR_REQUIRE_DATA is set"; exit 1
    fi
    echo "SKIP: no contract at $contract to compare proto/PROTOCOL.md with"; exit 77
fi
if ! head -1 "$copy" | grep -q '^> The normative text is' || [ -n "$(sed -n 2p "$copy")" ]; then
    echo "FAIL $copy does not open with its note and a blank line"; exit 1
fi
if tail -n +3 "$copy" | cmp -s - "$contract"; then
    echo "ok   $copy is the contract $contract"; exit 0
fi
echo "FAIL $copy differs from $contract below its note; refresh it with"
echo "  { head -2 $copy; cat $contract; } >$copy.new && mv $copy.new $copy"
tail -n +3 "$copy" | diff -u --label "$copy" --label "$contract" - "$contract" | head -40
exit 1
