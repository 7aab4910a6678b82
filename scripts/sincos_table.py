#!/usr/bin/env python3
"""The table of src/dynamics/sine/glibc.rs: for k = 0..110, sin(k/128) and cos(k/128),
each as the nearest double and the nearest double to the rest, from Taylor series
summed to 80 significant digits. Prints the Rust rows."""
from decimal import Decimal, getcontext
import struct

getcontext().prec = 80
EPS = Decimal(10) ** -75


def series(x, first, power):
    """sum_n (-1)^n x^(2n+power) / (2n+power)!, from its first term."""
    total, term, n = Decimal(0), first, power
    while abs(term) > EPS:
        total += term
        n += 2
        term = -term * x * x / ((n - 1) * n)
    return total


def nearest(d):
    # Python's float() of a decimal string is correctly rounded.
    return float(format(d, ".40e"))


def bits(f):
    return "0x%016x" % struct.unpack("<Q", struct.pack("<d", f))[0]


for k in range(110):
    x = Decimal(k) / 128
    row = []
    for v in (series(x, x, 1), series(x, Decimal(1), 0)):
        hi = nearest(v)
        row += [hi, nearest(v - Decimal(hi))]
    print("    [%s]," % ", ".join("h(%s)" % bits(f) for f in row))
