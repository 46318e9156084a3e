"""Does a batched matmul give a member's rows the whole batch's bits when only some members are in it?

For 16 members and several shapes of the project's batched products, 200 random subsets of the
members, each multiplied (1) as a plain selection and (2) with every member at a place of its own
index's parity in the batch (:func:`dhp_torch.training.verify.parity_batch`), against the same rows
of the whole batch's product. Prints, per shape, how many subsets differed in any bit either way.

    python experiments/batch_parity.py
"""

from __future__ import annotations

import torch

from dhp_torch.training.verify import parity_batch

E, TRIALS = 16, 200
SHAPES = [  # (A's rows, A's columns, B's columns, Aᵀ·B instead of A·B)
    (33, 5, 8, False),
    (33, 9, 8, False),
    (33, 8, 1, False),
    (528, 7, 8, False),
    (64, 3, 8, False),
    (1, 7, 8, False),
    (33, 11, 11, False),
    (2000, 27, 27, True),
    (2000, 27, 9, True),
]


def main() -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    print("| shape | plain selection differs | parity kept differs |\n|---|---|---|")
    for rows, cols, out, transposed in SHAPES:
        A = torch.randn(E, rows, cols, dtype=torch.float64)
        B = torch.randn(E, rows if transposed else cols, out, dtype=torch.float64)

        def product(a, b, t=transposed):
            return a.transpose(1, 2) @ b if t else a @ b

        whole = product(A, B)
        g = torch.Generator().manual_seed(1)
        plain = kept = 0
        for _ in range(TRIALS):
            k = int(torch.randint(1, E, (1,), generator=g))
            subset = torch.randperm(E, generator=g)[:k].sort().values.tolist()
            plain += not torch.equal(product(A[subset], B[subset]), whole[subset])
            src, place = parity_batch(subset)
            kept += not torch.equal(product(A[src], B[src])[place], whole[subset])
        inner = rows if transposed else cols
        shape = f"({rows}×{cols})" + ("ᵀ" if transposed else "") + f" · ({inner}×{out})"
        print(f"| {shape} | {plain}/{TRIALS} | {kept}/{TRIALS} |")


if __name__ == "__main__":
    main()
