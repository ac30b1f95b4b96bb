"""Numbers as the paper prints them: "F(2, 22) = 26.531, p < .001" and "p = .17*".

Pan et al. print three decimals with trailing zeros dropped, no leading zero below 1
(".999", "p = .43"), and mark Greenhouse–Geisser-corrected tests with an asterisk.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["fmt_num", "fmt_df", "fmt_p", "apa_f"]


def fmt_num(x: float, digits: int = 3, leading_zero: bool = False) -> str:
    """``fmt_num(0.4301) == ".43"``, ``fmt_num(26.5312) == "26.531"``."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "NA"
    s = f"{x:.{digits}f}".rstrip("0").rstrip(".")
    if s in ("-0", ""):
        s = "0"
    if not leading_zero and abs(x) < 1:
        s = s.replace("0.", ".", 1)
    return s


def fmt_df(x: float) -> str:
    """Whole df as integers, corrected df with up to three decimals: "2", "30.54"; "NA" where
    it is not defined (a correction of data without variance)."""
    if x is None or math.isnan(x):
        return "NA"
    return str(int(round(x))) if abs(x - round(x)) < 1e-9 else fmt_num(x, 3, leading_zero=True)


def fmt_p(p: float) -> str:
    """``"p < .001"`` below .001, else ``"p = .007"`` (three decimals, zeros stripped)."""
    if p is None or math.isnan(p):
        return "p = NA"
    if p < 0.001:
        return "p < .001"
    return f"p = {fmt_num(p)}"


def apa_f(row: Mapping, style: str = "mm23") -> str:
    """The sentence fragment for one ANOVA row, with the correction it had applied.

    ``style="mm23"``: the paper's "F(2.776, 30.54) = .264, p = .836*".
    ``style="apa"``: APA 7 as R's apa::anova_apa, "F(1.15, 21.93) = 5.11, p = .030,
    petasq = .21" (two decimals, p with three, partial η² appended).
    """
    corrected = row.get("correction") not in (None, "none")
    df1 = row["df1_corrected"] if corrected else row["df1"]
    df2 = row["df2_corrected"] if corrected else row["df2"]
    p = row["p_corrected"] if corrected else row["p"]
    if style == "apa":

        def df(x: float) -> str:
            if math.isnan(x):
                return "NA"
            return str(int(round(x))) if abs(x - round(x)) < 1e-9 else f"{x:.2f}"

        ptxt = "p < .001" if p < 0.001 else f"p = {p:.3f}".replace("0.", ".", 1)
        es = row["np2"]
        estxt = "petasq < .01" if es < 0.01 else f"petasq = {es:.2f}".replace("0.", ".", 1)
        return f"F({df(df1)}, {df(df2)}) = {row['F']:.2f}, {ptxt}, {estxt}"
    if style != "mm23":
        raise ValueError(f"style must be 'mm23' or 'apa', got {style!r}")
    mark = "*" if corrected else ""
    return f"F({fmt_df(df1)}, {fmt_df(df2)}) = {fmt_num(row['F'])}, {fmt_p(p)}{mark}"
