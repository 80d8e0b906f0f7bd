"""geometry.native_output.silenced: what is written to a file descriptor inside the block
goes nowhere, and the descriptor works again after it."""

import os

from geometry.native_output import silenced


def test_silenced_drops_writes_to_the_descriptor_and_restores_it(capfd):
    os.write(1, b"before\n")
    with silenced(1):
        os.write(1, b"native chatter\n")
    os.write(1, b"after\n")
    with silenced(2):
        os.write(2, b"native warning\n")
    os.write(2, b"error after\n")
    out, err = capfd.readouterr()
    assert out == "before\nafter\n"
    assert err == "error after\n"


def test_silenced_restores_the_descriptor_when_the_block_raises(capfd):
    try:
        with silenced(1):
            raise RuntimeError("solver failed")
    except RuntimeError:
        pass
    os.write(1, b"still here\n")
    assert capfd.readouterr().out == "still here\n"
