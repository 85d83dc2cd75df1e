"""A tiny net with a residual and a concat, small enough to cost by hand."""

import torch
from torch import nn

from halo_train.layers import IMAGE, Conv, Widths


class ToyNet(nn.Module):
    """c1: img->a (3x3 s2); c2: a->b (1x1); c3: b->a (3x3, added to c1's
    output, so a has two members); c4: cat[a, b]->c (1x1); out: c->2 (1x1)."""

    def __init__(self, widths=None, base=(16, 8, 8)):
        super().__init__()
        ws = Widths(widths)
        a, b, c = base
        self.base = base
        self.c1 = Conv(ws, (IMAGE,), "a", a, 3, 2)
        self.c2 = Conv(ws, ("a",), "b", b, 1)
        self.c3 = Conv(ws, ("b",), "a", a, 3)
        self.c4 = Conv(ws, ("a", "b"), "c", c, 1)
        self.out = Conv(ws, ("c",), "", 0, 1, bn=False, fixed_out=2)
        self.widths = dict(ws.widths)

    def rebuild(self, widths):
        return ToyNet(widths, self.base)

    def forward(self, x):
        a = self.c1(x)
        b = self.c2(a)
        a = a + self.c3(b)
        return self.out(self.c4(torch.cat([a, b], 1)))
