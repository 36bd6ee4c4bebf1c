# browser tests (browser.test.mjs via run.sh): registered as soon as
# `cvrd serve` lands on main.
