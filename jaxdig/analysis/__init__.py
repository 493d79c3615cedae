"""Statistics of digger runs: the paper's observables and fits, better
power-law fits, and Table I (SPEC sections 6 and 7).

Everything here works on the :class:`xarray.Dataset` that :func:`jaxdig.run`
returns or :func:`jaxdig.load` reads, vectorised over realisations with
numpy and xarray. The module imports numpy, scipy, xarray and the pure-Python
parts of jaxdig, never JAX, so the command line analyses files quickly.

Observables (per realisation, docs/model.md §6)
-------------------------------------
An *ejection event* is a recorded bump of kind ``ejection`` (one event however
many grains it captured). Its position is the relaxed digger centre after that
bump. Between consecutive events k and k+1:

- ``delta_L``: the distance between the two relaxed positions (d_s; the
  positions are unwrapped under periodic boundaries);
- ``delta_L_heading``: the same displacement projected on the heading;
- ``delta_N_push``: the pushes made in between (``n_push`` at event k+1 minus
  ``n_push`` at event k). It is 0 when two ejections follow each other.

With ``include_start=True`` the initial relaxed position (bump 0) counts as
an event too, so the distance walked before the first ejection is one more
interval. The default leaves it out, as the paper does.

The paper's fits ("log-binned density fits")
--------------------------------------------
For each realisation, x = Delta L / Delta L^max (and Delta N / Delta N^max)
lies in (0, 1]. Bin j of the logarithmic bins holds

    10**(-(j+1)/b) <= x < 10**(-j/b)        (j = 0, 1, ...; x = 1 goes in bin 0)

with ``b = bins_per_decade`` (default 4), the binning parameter. The density
in a bin is ``count / (n * width)``, with n the realisation's positive values.
Bins with fewer than ``min_count`` values (default 1) are left out; zeros
(Delta N = 0) have no logarithm and are left out too (``n_zero_delta_N``
counts them). A least-squares line ``log10 P = c + m log10 x_c`` through the
bins' geometric centres x_c gives the slope m (``slope_delta_L``,
``slope_delta_N``) and its standard error ``sqrt(SSR / (k - 2) / Sxx)``
(k fitted bins: the slope needs k >= 2, its error k >= 3; otherwise NaN).

The parenthesised value of Table I, ``slope_*_pooled``: take the
realisations with the smallest and the largest slope and fit one line
through the binned points of both (the realisation itself when only one has a
slope).

With ~50 intervals per realisation this fit is biased where the values span
little range: on samples of x**-0.8 over 1.4 decades it gives m = -0.57 +- 0.19
(400 synthetic realisations of 49 values), over 3 decades -0.80 +- 0.07, and on
counts 1..5000 -0.84 +- 0.05; the maximum-likelihood exponents below give
0.80 +- 0.16, 0.81 +- 0.08 and 0.79 +- 0.06 on the same samples.

Maximum-likelihood exponents (better than the paper's fits)
-----------------------------------------------------------
A power law truncated to the observed range, p(x) proportional to x**-alpha
on [x_min, x_max] (x_min, x_max the sample's smallest and largest value, their
maximum-likelihood estimates), for any real alpha:

- continuous for Delta L (d_s): in y = ln x it is a truncated exponential,
  and the likelihood equation mean(ln x) = E_alpha[ln X] has a closed-form
  right-hand side, solved by bisection;
- discrete for Delta N (integers k >= 1, the zeros left out): the
  normaliser is the finite sum over k_min..k_max, and mean(ln k) =
  E_alpha[ln K] is solved by safeguarded Newton iterations.

Both are exponential families in ln x, so the log-likelihood is concave in
alpha and the root is its maximum. The standard error is the Fisher one,
``1 / sqrt(n Var_alpha[ln X])``; the confidence interval is the percentile
bootstrap (``n_boot`` resamples with replacement, x_min and x_max refitted in
each; ``level`` default 0.95). Fits are made per realisation and on the
values of all realisations pooled (raw values in d_s or pushes, not
normalised, so the pooled Delta N stay integers): ``alpha_*_all``. The paper's
slope m corresponds to -alpha.

Likelihood-ratio tests (Vuong's test, as in Clauset, Shalizi and Newman,
SIAM Rev. 51, 661 (2009)) compare the power law with an exponential and with
a lognormal, each truncated to the same range (discrete versions on the same
integer support for Delta N) and fitted by maximum likelihood: with l_i the
difference of the log-likelihoods of observation i, ``llr = sum(l_i)``
(positive favours the power law) and the two-sided p-value
``erfc(|z| / sqrt 2)``, ``z = llr / (sqrt(n) sd(l))``. A small p says the sign
of llr is significant; a large one that the data cannot tell the two apart.

Resistance force (docs/model.md §5.4, 6)
------------------------------
f_R along x and y is, by default, the sum over contacts of the absolute
component of the grains' force on the digger right after each push
(``resistance_abs``); ``force="net"`` uses the absolute net force components
instead. Normalised by the realisation's largest value, it is binned on
``force_bins`` equal bins on [0, 1] and ``ln P = c + m f / f^max`` is fitted
by least squares (``slope_force``; the paper's -3.25 in x and -3.46 in y),
per realisation and with all realisations' normalised values pooled.
``force_until_ejections`` keeps only the pushes made before that many grains
were ejected (the paper's (D_d / d_L)^2 ~ 49).

Table I
-------
:func:`table` reduces analyses to Table I's columns, mean +- sample standard
deviation (ddof 1) over realisations, with the pooled slopes and the pooled
MLE exponents, and :func:`render_table` shows it beside the paper's values.

The package, by concept: :mod:`~jaxdig.analysis.observables` (events,
intervals, :func:`analyze`, the analysis file), :mod:`~jaxdig.analysis.fits`
(least squares on log-binned densities, maximum-likelihood power laws),
:mod:`~jaxdig.analysis.table` (Table I and the comparison with the paper),
and :mod:`~jaxdig.analysis.compare` (samples for comparing runs, for
benchmarks and scripts; not re-exported here).
"""

from jaxdig.analysis.fits import (fit_power_law, fit_power_laws, line_fit, log_binned_density,
                                  pooled_extreme_fit)
from jaxdig.analysis.observables import (ANALYSIS_FORMAT, REQUIRED, analyze, events, load,
                                         open_dataset, save)
from jaxdig.analysis.table import (COMPARED, PAPER_EXPERIMENT_ROWS, PAPER_REALISATIONS,
                                   PAPER_TABLE_I, paper_comparison, render_comparison,
                                   render_table, table)

__all__ = [
    "ANALYSIS_FORMAT", "PAPER_TABLE_I", "analyze", "table", "render_table", "paper_comparison",
    "render_comparison", "log_binned_density", "line_fit", "pooled_extreme_fit", "fit_power_law",
    "fit_power_laws", "events", "save", "load", "open_dataset", "REQUIRED", "COMPARED",
    "PAPER_REALISATIONS", "PAPER_EXPERIMENT_ROWS",
]
