import io

from morphlib.progress import progress


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_not_a_terminal_prints_nothing():
    stream = io.StringIO()
    assert list(progress(range(7), desc="work", stream=stream)) == list(range(7))
    assert stream.getvalue() == ""


def test_terminal_draws_a_bar_with_the_total():
    stream = FakeTerminal()
    items = list(progress(range(7), desc="work", stream=stream, min_interval=0))
    assert items == list(range(7))
    text = stream.getvalue()
    assert "work" in text and "7/7" in text
    assert "?" not in text.rsplit("\r", 1)[-1]  # the last redraw has a rate and an ETA, not "?"


def test_generator_without_len_takes_the_given_total():
    stream = FakeTerminal()
    assert list(progress((i for i in range(4)), desc="gen", total=4, stream=stream, min_interval=0)) == [0, 1, 2, 3]
    assert "4/4" in stream.getvalue()
