# sourced by tests/a.sh: its function is no program there
helper_depcheck() { nosuchprogram_depcheck --x; }
