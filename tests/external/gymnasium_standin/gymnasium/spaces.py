"""gymnasium.spaces, as far as SMAClite builds them."""


class Discrete:
    def __init__(self, n, seed=None, start=0):
        self.n, self.start = int(n), start


class Box:
    def __init__(self, low, high, shape=None, dtype=None, seed=None):
        self.low, self.high, self.shape, self.dtype = low, high, shape, dtype


class Tuple:
    def __init__(self, spaces, seed=None):
        self.spaces = tuple(spaces)

    def __getitem__(self, i):
        return self.spaces[i]

    def __len__(self):
        return len(self.spaces)
