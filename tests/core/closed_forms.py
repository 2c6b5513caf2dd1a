"""Closed-form form factors (Howell's catalogue) that the core tests check against."""
import math


def howell_b3(a, b, c):
    """Element on the normal through a corner of a parallel a x b rectangle at distance c (B-3)."""
    A, B = a / c, b / c
    sa, sb = math.sqrt(1 + A * A), math.sqrt(1 + B * B)
    return (A / sa * math.atan(B / sa) + B / sb * math.atan(A / sb)) / (2 * math.pi)


def howell_b4(a, b, c):
    """Element to a perpendicular rectangle (B-4).

    The rectangle stands on the element's plane, at distance ``c`` from the
    element, ``b`` wide along the line where the planes meet (the element is
    opposite one end of that edge) and ``a`` high:
    F = 1/(2 pi) [atan(1/Y) - Y / sqrt(X^2+Y^2) atan(1/sqrt(X^2+Y^2))],
    X = a/b, Y = c/b.
    """
    X, Y = a / b, c / b
    s = math.sqrt(X * X + Y * Y)
    return (math.atan(1 / Y) - Y / s * math.atan(1 / s)) / (2 * math.pi)


def F_parallel(a, b, c):
    """Rectangle a x b to a parallel, directly opposite one at distance c (C-11)."""
    X, Y = a / c, b / c
    return 2 / (math.pi * X * Y) * (
        math.log(math.sqrt((1 + X * X) * (1 + Y * Y) / (1 + X * X + Y * Y)))
        + X * math.sqrt(1 + Y * Y) * math.atan(X / math.sqrt(1 + Y * Y))
        + Y * math.sqrt(1 + X * X) * math.atan(Y / math.sqrt(1 + X * X))
        - X * math.atan(X) - Y * math.atan(Y))


def F_perpendicular(h, w, l):
    """Rectangle w x l to a perpendicular h x l one sharing the edge l (C-14)."""
    H, W = h / l, w / l
    S = H * H + W * W
    log = 0.25 * (math.log((1 + W * W) * (1 + H * H) / (1 + S))
                  + W * W * math.log(W * W * (1 + S) / ((1 + W * W) * S))
                  + H * H * math.log(H * H * (1 + S) / ((1 + H * H) * S)))
    return (W * math.atan(1 / W) + H * math.atan(1 / H)
            - math.sqrt(S) * math.atan(1 / math.sqrt(S)) + log) / (math.pi * W)
