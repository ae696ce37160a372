//! The `.hgrm` text: what Java HdrHistogram's
//! `AbstractHistogram.outputPercentileDistribution(out, 5, 1000.0)` writes for the same data, byte
//! for byte, so HdrHistogram's plotter and every tool written against the Java output read our
//! recordings' `latency/*.hgrm` attachments and fes-bench's files.
//!
//! Three things keep it exact rather than merely similar:
//! - The percentile steps are Java's `PercentileIterator`, reimplemented here, not the Rust
//!   crate's `iter_quantiles`: Java counts levels in percent (0, 10, 20, 30, ... are exact
//!   doubles) where the crate counts quantiles (0.1 + 0.1 + 0.1 = 0.30000000000000004), so at a
//!   bucket holding exactly 30 % of the samples Java prints a line and the crate moves on to the
//!   next bucket. Each line's value is the bucket's highest equivalent value, its count the
//!   cumulative count, and after the last bucket comes one more line at percentile 1.0 without
//!   the `1/(1-Percentile)` column.
//! - Mean and standard deviation are summed as Java sums them (the crate divides each term by
//!   the total count first, which can differ in the last digit).
//! - Numbers are printed as `java.util.Formatter`'s `%.Nf` prints them: the digits of
//!   `Double.toString` (the shortest that read back to the same double), rounded half up. Rust's
//!   `{:.N}` rounds the exact binary value instead: a mean of 0.2875 us is `0.288` in Java and
//!   `0.287` in Rust.

use std::fmt::Write;

use hdrhistogram::Histogram;

/// Reporting points per halving of the distance to 100 %: Java's default.
const TICKS_PER_HALF_DISTANCE: u32 = 5;

/// The histograms count ns; the files show us, as HdrHistogram's own tools do for ns data.
const NS_PER_US: f64 = 1000.0;

/// HdrHistogram's percentile-distribution text of an ns histogram, values in us.
pub fn percentile_distribution(h: &Histogram<u64>) -> String {
    distribution(h, TICKS_PER_HALF_DISTANCE, NS_PER_US)
}

/// `outputPercentileDistribution(out, ticks, scale)` in Java's plain-text (not CSV) form.
fn distribution(h: &Histogram<u64>, ticks: u32, scale: f64) -> String {
    let digits = usize::from(h.sigfig());
    let mut s = format!(
        "{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    for step in percentile_steps(h, ticks) {
        let value = java_fixed(step.value as f64 / scale, digits);
        let percentile = java_fixed(step.percent / 100.0, 12);
        // Java compares the level with 100.0 itself, so do we.
        #[allow(clippy::float_cmp)]
        if step.percent != 100.0 {
            let inverse = java_fixed(1.0 / (1.0 - step.percent / 100.0), 2);
            let _ = writeln!(
                s,
                "{value:>12} {percentile:>2} {:>10} {inverse:>14}",
                step.total_count
            );
        } else {
            let _ = writeln!(s, "{value:>12} {percentile:>2} {:>10}", step.total_count);
        }
    }
    let (mean, stdev) = mean_and_stdev(h);
    let _ = writeln!(
        s,
        "#[Mean    = {:>12}, StdDeviation   = {:>12}]",
        java_fixed(mean / scale, digits),
        java_fixed(stdev / scale, digits)
    );
    let _ = writeln!(
        s,
        "#[Max     = {:>12}, Total count    = {:>12}]",
        java_fixed(h.max() as f64 / scale, digits),
        h.len()
    );
    let buckets = usize::from(h.buckets());
    // The counts array holds (buckets + 1) half sub-buckets (Java's getLengthForNumberOfBuckets).
    let sub_buckets = 2 * h.distinct_values() / (buckets + 1);
    let _ = writeln!(
        s,
        "#[Buckets = {buckets:>12}, SubBuckets     = {sub_buckets:>12}]"
    );
    s
}

/// One line of the distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Step {
    /// Highest value equivalent to the bucket's (histogram units).
    value: u64,
    /// The percentile level iterated to (0..=100), not the bucket's own percentile.
    percent: f64,
    /// Samples at or below `value`.
    total_count: u64,
}

/// Java's `PercentileIterator`: levels start at 0 % and advance by a tick that halves each time
/// the remaining distance to 100 % halves; a bucket is reported once for each level its
/// cumulative percentile reaches, the last bucket once more at exactly 100 %.
fn percentile_steps(h: &Histogram<u64>, ticks: u32) -> Vec<Step> {
    let total = h.len();
    let mut steps = Vec::new();
    let mut level = 0.0_f64;
    let mut cumulative = 0_u64;
    // Only buckets with a count can reach a level (Java's `reachedIterationLevel` refuses empty
    // ones), so the recorded buckets are all the iterator needs.
    for bucket in h.iter_recorded() {
        cumulative += bucket.count_at_value();
        let value = bucket.value_iterated_to();
        let percent = 100.0 * cumulative as f64 / total as f64;
        let step = |percent| Step {
            value,
            percent,
            total_count: cumulative,
        };
        if cumulative >= total {
            // Java's `hasNext` stops as soon as the total is reached: one line at the current
            // level, then the extra step to 100 %.
            steps.push(step(level));
            steps.push(step(100.0));
            break;
        }
        while percent >= level {
            steps.push(step(level));
            level = next_level(level, ticks);
        }
    }
    steps
}

/// Java's `PercentileIterator.incrementIterationLevel`, same operations in the same order.
fn next_level(level: f64, ticks: u32) -> f64 {
    let halvings = ((100.0 / (100.0 - level)).ln() / 2.0_f64.ln()) as u32;
    let reporting_ticks = u64::from(ticks) << (halvings + 1).min(62);
    level + 100.0 / reporting_ticks as f64
}

/// Java's `getMean` and `getStdDeviation`: each recorded bucket counts at its median equivalent
/// value; the sums are divided by the total count at the end.
fn mean_and_stdev(h: &Histogram<u64>) -> (f64, f64) {
    if h.is_empty() {
        return (0.0, 0.0);
    }
    let median = |v: u64| h.median_equivalent(v) as f64;
    let total = h.len() as f64;
    let sum: f64 = h.iter_recorded().fold(0.0, |sum, b| {
        sum + median(b.value_iterated_to()) * b.count_at_value() as f64
    });
    let mean = sum / total;
    let squares = h.iter_recorded().fold(0.0, |sum, b| {
        let deviation = median(b.value_iterated_to()) - mean;
        sum + deviation * deviation * b.count_at_value() as f64
    });
    (mean, (squares / total).sqrt())
}

/// `String.format(Locale.US, "%.{decimals}f", x)` of a finite double: the shortest decimal
/// digits that read back as `x` (what `Double.toString` and Rust's `{:e}` both give), rounded
/// half up at `decimals` places (java.util.Formatter's documented rule).
fn java_fixed(x: f64, decimals: usize) -> String {
    debug_assert!(x.is_finite(), "{x}");
    let sci = format!("{:e}", x.abs());
    let (mantissa, exponent) = sci.split_once('e').expect("{:e} always has an exponent");
    let exponent: i64 = exponent.parse().expect("{:e} writes an integer exponent");
    let digits: Vec<u8> = mantissa
        .bytes()
        .filter(u8::is_ascii_digit)
        .map(|b| b - b'0')
        .collect();
    // x = 0.d1 d2 d3 ... * 10^(exponent + 1); keep the digits down to 10^-decimals.
    let keep = exponent + 1 + decimals as i64;
    let mut kept: Vec<u8> = if keep > 0 {
        let keep = keep as usize;
        let mut v: Vec<u8> = digits.iter().copied().take(keep).collect();
        v.resize(keep, 0);
        v
    } else {
        Vec::new()
    };
    // Below 10^-(decimals+1) (keep < 0) x rounds to zero whatever its digits.
    let first_dropped = usize::try_from(keep).map_or(0, |k| digits.get(k).copied().unwrap_or(0));
    if first_dropped >= 5 {
        // Half up: add one unit in the last kept place, carrying.
        let mut i = kept.len();
        loop {
            if i == 0 {
                kept.insert(0, 1);
                break;
            }
            i -= 1;
            if kept[i] == 9 {
                kept[i] = 0;
            } else {
                kept[i] += 1;
                break;
            }
        }
    }
    // Pad so there is at least one digit before the point.
    while kept.len() < decimals + 1 {
        kept.insert(0, 0);
    }
    let point = kept.len() - decimals;
    let mut s = String::with_capacity(kept.len() + 2);
    if x.is_sign_negative() && kept.iter().any(|&d| d != 0) {
        s.push('-');
    }
    for (i, d) in kept.iter().enumerate() {
        if i == point {
            s.push('.');
        }
        s.push(char::from(b'0' + d));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::latency::MAX_TRACKED_NS;

    fn histogram(low: u64, high: u64, values: &[u64]) -> Histogram<u64> {
        let mut h = Histogram::new_with_bounds(low, high, 3).unwrap();
        for &v in values {
            h.record(v).unwrap();
        }
        h
    }

    /// The histogram every process and the report use (`Latency::new`, `report::hops`).
    fn latency_histogram(values: &[u64]) -> Histogram<u64> {
        histogram(1, MAX_TRACKED_NS, values)
    }

    #[test]
    fn formatting_rounds_like_java_formatter() {
        let cases = [
            // Ties on the shortest digits round up, whatever the binary value below them.
            (0.2875, 3, "0.288"),
            (1.0005, 3, "1.001"),
            (0.125, 2, "0.13"),
            (2.5, 0, "3"),
            // Ordinary rounding, carries and padding.
            (1.0 / 0.7, 2, "1.43"),
            (9.9996, 3, "10.000"),
            (999.9995, 3, "1000.000"),
            (0.0, 3, "0.000"),
            (0.0004, 3, "0.000"),
            (0.0005, 3, "0.001"),
            (0.00004, 3, "0.000"),
            (123456.0, 3, "123456.000"),
            (0.3, 12, "0.300000000000"),
            (0.9990234375, 12, "0.999023437500"),
            (1e-20, 12, "0.000000000000"),
            (-1.25, 1, "-1.3"),
            (60_000_000.0, 3, "60000000.000"),
        ];
        for (x, decimals, expected) in cases {
            assert_eq!(
                java_fixed(x, decimals),
                expected,
                "{x} to {decimals} places"
            );
        }
        // The case that tells the two rules apart: Rust's own formatting would print 0.287.
        assert_eq!(format!("{:.3}", 0.2875), "0.287");
    }

    /// Two ports of the Java code pin their output for these values in their tests:
    /// HdrHistogramJS (`src/Histogram.spec.ts`, "should compute percentile distribution") and
    /// HdrHistogram_vala (`tests/Histogram.test.vala`, "output_percentile_distribution"). Their
    /// expected texts, with the histograms they used. (No text written by Java itself together
    /// with the values that made it was found; HdrHistogram's GoogleChartsExample files are an
    /// older format without their data.)
    #[test]
    fn matches_the_reference_outputs_of_the_ports() {
        let js = histogram(1, (1 << 53) - 1, &[25, 50, 75]);
        let expected_js = "       Value     Percentile TotalCount 1/(1-Percentile)

      25.000 0.000000000000          1           1.00
      25.000 0.100000000000          1           1.11
      25.000 0.200000000000          1           1.25
      25.000 0.300000000000          1           1.43
      50.000 0.400000000000          2           1.67
      50.000 0.500000000000          2           2.00
      50.000 0.550000000000          2           2.22
      50.000 0.600000000000          2           2.50
      50.000 0.650000000000          2           2.86
      75.000 0.700000000000          3           3.33
      75.000 1.000000000000          3
#[Mean    =       50.000, StdDeviation   =       20.412]
#[Max     =       75.000, Total count    =            3]
#[Buckets =           43, SubBuckets     =         2048]
";
        assert_eq!(distribution(&js, 5, 1.0), expected_js);

        let vala = histogram(1, 3_600_000_000_000, &[100, 200, 250, 600]);
        let expected_vala = "       Value     Percentile TotalCount 1/(1-Percentile)

     100.000 0.000000000000          1           1.00
     100.000 0.100000000000          1           1.11
     100.000 0.200000000000          1           1.25
     200.000 0.300000000000          2           1.43
     200.000 0.400000000000          2           1.67
     200.000 0.500000000000          2           2.00
     250.000 0.550000000000          3           2.22
     250.000 0.600000000000          3           2.50
     250.000 0.650000000000          3           2.86
     250.000 0.700000000000          3           3.33
     250.000 0.750000000000          3           4.00
     600.000 0.775000000000          4           4.44
     600.000 1.000000000000          4
#[Mean    =      287.500, StdDeviation   =      188.331]
#[Max     =      600.000, Total count    =            4]
#[Buckets =           32, SubBuckets     =         2048]
";
        assert_eq!(distribution(&vala, 5, 1.0), expected_vala);
    }

    /// Derived by hand from the Java code (no reference output exists for these values):
    /// 1..10 us in our histogram (1 ns .. 60 s, 3 digits: 2048 sub-buckets, 2048 << 25 > 60e9
    /// so 26 buckets). From 2048 ns the buckets are 2, 4, 8 ns wide, so 3000 ns prints as its
    /// highest equivalent 3001, 5000 as 5003, 9000 as 9007, and counts at its median (3001,
    /// 5002, 9004): mean 55018 / 10 = 5501.8 ns, stdev sqrt(82572017.6 / 10) = 2873.53 ns.
    /// Levels: +10 % up to 50 %, +5 % to 75 %, +2.5 % to 87.5 %, then +1.25 %; a bucket holding
    /// exactly k * 10 % is reported at level k * 10 % (the Rust crate's quantile iterator skips
    /// 30 %, 60 %, 70 %, 80 % and 90 % to the next bucket, by one ulp); the last bucket once at
    /// the level it reaches (91.25 %) and once at 100 %.
    #[test]
    fn a_small_latency_histogram_prints_as_java_prints_it() {
        let h = latency_histogram(&(1..=10).map(|k| k * 1000).collect::<Vec<_>>());
        let expected = "       Value     Percentile TotalCount 1/(1-Percentile)

       1.000 0.000000000000          1           1.00
       1.000 0.100000000000          1           1.11
       2.000 0.200000000000          2           1.25
       3.001 0.300000000000          3           1.43
       4.001 0.400000000000          4           1.67
       5.003 0.500000000000          5           2.00
       6.003 0.550000000000          6           2.22
       6.003 0.600000000000          6           2.50
       7.003 0.650000000000          7           2.86
       7.003 0.700000000000          7           3.33
       8.003 0.750000000000          8           4.00
       8.003 0.775000000000          8           4.44
       8.003 0.800000000000          8           5.00
       9.007 0.825000000000          9           5.71
       9.007 0.850000000000          9           6.67
       9.007 0.875000000000          9           8.00
       9.007 0.887500000000          9           8.89
       9.007 0.900000000000          9          10.00
      10.007 0.912500000000         10          11.43
      10.007 1.000000000000         10
#[Mean    =        5.502, StdDeviation   =        2.874]
#[Max     =       10.007, Total count    =           10]
#[Buckets =           26, SubBuckets     =         2048]
";
        assert_eq!(percentile_distribution(&h), expected);
    }

    #[test]
    fn the_footer_rounds_as_java_does() {
        // Mean 287.5 ns = 0.2875 us: Java's Formatter prints 0.288.
        let h = latency_histogram(&[100, 200, 250, 600]);
        let text = percentile_distribution(&h);
        assert!(
            text.contains("#[Mean    =        0.288, StdDeviation   =        0.188]\n"),
            "{text}"
        );
    }

    #[test]
    fn an_empty_histogram_is_the_header_and_the_footer() {
        assert_eq!(
            percentile_distribution(&latency_histogram(&[])),
            "       Value     Percentile TotalCount 1/(1-Percentile)

#[Mean    =        0.000, StdDeviation   =        0.000]
#[Max     =        0.000, Total count    =            0]
#[Buckets =           26, SubBuckets     =         2048]
"
        );
    }

    /// What HdrHistogram's plotter (`GoogleChartsExample/plotFiles.html`) reads: lines not
    /// starting with `#` that split on spaces into 4 fields, column 0 the value and column 3 the
    /// 1/(1-percentile) axis, both numbers. Checked on a long-tailed seeded distribution, as
    /// latencies are.
    #[test]
    fn the_output_parses_as_the_plotter_expects() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(14);
        let mut h = Histogram::new_with_bounds(1, MAX_TRACKED_NS, 3).unwrap();
        for _ in 0..100_000 {
            // 20-80 us, with one sample in a hundred 1-20 ms late.
            let v = if rng.random_range(0..100) == 0 {
                rng.random_range(1_000_000..20_000_000)
            } else {
                rng.random_range(20_000..80_000)
            };
            h.record(v).unwrap();
        }
        let text = percentile_distribution(&h);
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some("       Value     Percentile TotalCount 1/(1-Percentile)")
        );
        assert_eq!(lines.next(), Some(""));
        let rows: Vec<Vec<&str>> = lines
            .clone()
            .take_while(|l| !l.starts_with('#'))
            .map(|l| l.split_whitespace().collect())
            .collect();
        let footer: Vec<&str> = lines.skip(rows.len()).collect();
        assert_eq!(footer.len(), 3, "{text}");
        assert!(footer.iter().all(|l| l.starts_with("#[")), "{text}");
        let (last, body) = rows.split_last().unwrap();
        assert!(body.len() > 50, "{} lines", body.len());
        let (mut prev_value, mut prev_p, mut prev_count) = (0.0, -1.0, 0);
        for row in body {
            assert_eq!(row.len(), 4, "{row:?}");
            let value: f64 = row[0].parse().unwrap();
            let p: f64 = row[1].parse().unwrap();
            let count: u64 = row[2].parse().unwrap();
            let inverse: f64 = row[3].parse().unwrap();
            assert!(
                value >= prev_value && p > prev_p && count >= prev_count,
                "{row:?}"
            );
            assert!(
                (inverse - 1.0 / (1.0 - p)).abs() <= 0.005 * inverse.max(1.0),
                "{row:?}"
            );
            (prev_value, prev_p, prev_count) = (value, p, count);
        }
        assert_eq!(last.len(), 3, "{last:?}");
        assert_eq!(last[1], "1.000000000000");
        assert_eq!(last[2], "100000");
        assert_eq!(last[0].parse::<f64>().unwrap(), h.max() as f64 / 1000.0);
        assert!(
            footer[1].contains("Total count    =       100000"),
            "{text}"
        );
    }
}
