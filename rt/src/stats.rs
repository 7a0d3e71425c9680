//! Latency statistics: an allocation-free nanosecond histogram, its summary in microseconds,
//! a cyclictest-style one-line rendering and an HdrHistogram interval log writer.

use std::io::{self, Write};
use std::time::{Duration, SystemTime};

use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Lowest distinguishable value of a [`LatencyHistogram`]: 1 ns.
pub const LOWEST_NS: u64 = 1;
/// Highest trackable value of a [`LatencyHistogram`]: 60 s; larger values are recorded as 60 s.
pub const HIGHEST_NS: u64 = 60_000_000_000;
/// Significant decimal digits kept: values are exact to within 1 part in 1000 (0.1 %).
pub const SIGNIFICANT_DIGITS: u8 = 3;

/// A histogram of latencies in nanoseconds over the fixed range [`LOWEST_NS`]..=[`HIGHEST_NS`]
/// with [`SIGNIFICANT_DIGITS`] significant digits.
///
/// All buckets are allocated by [`LatencyHistogram::new`] (about 300 KiB of counts) and
/// auto-resize is off, so [`LatencyHistogram::record`] never allocates and may be called in a
/// real-time loop.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    hist: Histogram<u64>,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// Creates an empty histogram with every bucket allocated.
    pub fn new() -> Self {
        let hist = Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGNIFICANT_DIGITS)
            .expect("fixed histogram bounds are valid");
        LatencyHistogram { hist }
    }

    /// Records one latency of `ns` nanoseconds. Values above [`HIGHEST_NS`] are clamped to it
    /// (`saturating_record`); 0 is recorded as 0. Never allocates, never panics.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.hist.saturating_record(ns);
    }

    /// Number of values recorded.
    pub fn count(&self) -> u64 {
        self.hist.len()
    }

    /// Largest value recorded, in nanoseconds, to the histogram's precision (0 when empty).
    pub fn max_ns(&self) -> u64 {
        self.hist.max()
    }

    /// Empties the histogram, keeping its buckets (no allocation).
    pub fn reset(&mut self) {
        self.hist.reset();
    }

    /// Adds all values of `other` to `self` (same fixed range, so no allocation).
    pub fn add(&mut self, other: &LatencyHistogram) {
        self.hist
            .add(&other.hist)
            .expect("histograms of the same fixed range always add");
    }

    /// Adds every value of the HdrHistogram `other` (nanoseconds; decoded from an interval
    /// log, say); values beyond the fixed range saturate at its ends. Allocates nothing.
    pub fn add_hdr(&mut self, other: &Histogram<u64>) {
        for v in other.iter_recorded() {
            let ns = v.value_iterated_to().clamp(LOWEST_NS, HIGHEST_NS);
            // `saturating_record_n` never fails: the value is inside the range.
            self.hist.saturating_record_n(ns, v.count_at_value());
        }
    }

    /// The underlying HdrHistogram (values in nanoseconds).
    /// The value `ns` reads as in this histogram's quantiles, us: the top of its bucket
    /// (`value_at_quantile` reports bucket tops). A value is over a bound on a p99 exactly
    /// when this is, so counting "over" with it agrees with the reported p99.
    pub fn reported_us(&self, ns: u64) -> f64 {
        self.hist.highest_equivalent(ns) as f64 / 1000.0
    }

    pub fn histogram(&self) -> &Histogram<u64> {
        &self.hist
    }

    /// Summary in microseconds; see [`LatencySummary`].
    pub fn summary(&self) -> LatencySummary {
        if self.hist.is_empty() {
            return LatencySummary::empty();
        }
        let us = |ns: u64| Some(ns as f64 / 1000.0);
        LatencySummary {
            min: us(self.hist.min()),
            avg: Some(self.hist.mean() / 1000.0),
            p50: us(self.hist.value_at_quantile(0.5)),
            p99: us(self.hist.value_at_quantile(0.99)),
            p999: us(self.hist.value_at_quantile(0.999)),
            max: us(self.hist.max()),
            count: self.hist.len(),
        }
    }
}

/// Summary of a [`LatencyHistogram`] in MICROSECONDS.
///
/// `pNN` is the value at quantile NN % (`value_at_quantile`): the smallest recorded value
/// such that at least NN % of the recorded values are at or below it, reported as the highest
/// value equivalent to its bucket (so at most 0.1 % above the exact order statistic); `avg` is
/// the arithmetic mean `sum(v) / count` over bucket values; `min`/`max` are the extreme values
/// to the same precision. An empty histogram has `count` 0 and every value `None` (JSON `null`),
/// so that "no data" cannot be mistaken for "0 us".
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Smallest value (us).
    pub min: Option<f64>,
    /// Mean (us).
    pub avg: Option<f64>,
    /// Median (us).
    pub p50: Option<f64>,
    /// 99th percentile (us).
    pub p99: Option<f64>,
    /// 99.9th percentile (us).
    pub p999: Option<f64>,
    /// Largest value (us).
    pub max: Option<f64>,
    /// Number of values.
    pub count: u64,
}

impl LatencySummary {
    /// The summary of an empty histogram: count 0, all values `None`.
    pub fn empty() -> Self {
        LatencySummary {
            min: None,
            avg: None,
            p50: None,
            p99: None,
            p999: None,
            max: None,
            count: 0,
        }
    }
}

/// One line in the manner of cyclictest's summary, values in microseconds with one decimal,
/// each right-aligned in 7 columns, the name left-aligned in 20:
///
/// `round trip           min    12.3 avg    20.1 p50    18.0 p99    55.2 p99.9   175.0 max  2521.0 us  (n=60000)`
///
/// A missing value (empty histogram) prints as `-`.
pub fn cyclictest_line(name: &str, s: &LatencySummary) -> String {
    struct V(Option<f64>);
    impl std::fmt::Display for V {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            match self.0 {
                Some(v) => write!(f, "{v:>7.1}"),
                None => write!(f, "{:>7}", "-"),
            }
        }
    }
    format!(
        "{name:<20} min {} avg {} p50 {} p99 {} p99.9 {} max {} us  (n={})",
        V(s.min),
        V(s.avg),
        V(s.p50),
        V(s.p99),
        V(s.p999),
        V(s.max),
        s.count
    )
}

/// Writes an HdrHistogram interval log (the format of the Java `HistogramLogWriter`, read by
/// `HistogramLogProcessor`, HdrHistogram's plotter and
/// `hdrhistogram::serialization::interval_log::IntervalLogIterator`):
///
/// ```text
/// #<comment lines>
/// #[Histogram log format version 1.3]
/// #[StartTime: <seconds since epoch> (seconds since epoch)]
/// #[BaseTime: <seconds since epoch> (seconds since epoch)]
/// "StartTimestamp","Interval_Length","Interval_Max","Interval_Compressed_Histogram"
/// [Tag=<tag>,]<start s since BaseTime>,<length s>,<max ns>,<base64 V2 deflate histogram>
/// ```
///
/// Values (and so `Interval_Max`) are nanoseconds. Not for the real-time loop: each interval
/// serialises and compresses a histogram (allocates); call it from a reporting thread or after
/// the run.
pub struct IntervalLog<W: Write> {
    writer: W,
    serializer: V2DeflateSerializer,
}

impl<W: Write> IntervalLog<W> {
    /// Starts a log on `writer`: the `comment` lines (may contain `\n`; empty for none), the
    /// format version, and `start` as both StartTime and BaseTime, so that interval timestamps
    /// are seconds since `start`.
    pub fn new(mut writer: W, start: SystemTime, comment: &str) -> io::Result<Self> {
        let mut serializer = V2DeflateSerializer::new();
        {
            let mut builder = IntervalLogWriterBuilder::new();
            if !comment.is_empty() {
                builder.add_comment(comment);
            }
            builder
                .add_comment("[Histogram log format version 1.3]")
                .with_start_time(start)
                .with_base_time(start);
            builder.begin_log_with(&mut writer, &mut serializer)?;
        }
        writeln!(
            writer,
            "\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\""
        )?;
        Ok(IntervalLog { writer, serializer })
    }

    /// Appends one interval: `hist` recorded from `start_offset_ns` after the log's start for
    /// `duration_ns`, with an optional `tag` (no `,`, ` `, `\r` or `\n`; an invalid tag is
    /// an `InvalidInput` error).
    pub fn write_interval(
        &mut self,
        hist: &LatencyHistogram,
        start_offset_ns: u64,
        duration_ns: u64,
        tag: Option<&str>,
    ) -> io::Result<()> {
        let tag = match tag {
            None => None,
            Some(t) => Some(Tag::new(t).ok_or_else(|| {
                io::Error::new(io::ErrorKind::InvalidInput, format!("invalid tag {t:?}"))
            })?),
        };
        // A builder with no headers writes nothing by itself: only the interval line follows.
        let mut log = IntervalLogWriterBuilder::new()
            .begin_log_with(&mut self.writer, &mut self.serializer)?;
        log.write_histogram(
            hist.histogram(),
            Duration::from_nanos(start_offset_ns),
            Duration::from_nanos(duration_ns),
            tag,
        )
        .map_err(|e| io::Error::other(e.to_string()))
    }

    /// Writes a `#` comment line.
    pub fn write_comment(&mut self, text: &str) -> io::Result<()> {
        for line in text.split('\n') {
            writeln!(self.writer, "#{line}")?;
        }
        Ok(())
    }

    /// Flushes and returns the writer.
    pub fn into_inner(mut self) -> io::Result<W> {
        self.writer.flush()?;
        Ok(self.writer)
    }
}

impl<W: Write> std::fmt::Debug for IntervalLog<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IntervalLog").finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;

    fn close(actual: Option<f64>, expected: f64) -> bool {
        let a = actual.unwrap();
        (a - expected).abs() <= expected * 1e-3 + 1e-3
    }

    #[test]
    fn percentiles_of_1_to_1000_us() {
        let mut h = LatencyHistogram::new();
        for us in 1..=1000u64 {
            h.record(us * 1000);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert_eq!(h.count(), 1000);
        assert!(close(s.min, 1.0), "{s:?}");
        assert!(close(s.avg, 500.5), "{s:?}");
        assert!(close(s.p50, 500.0), "{s:?}");
        assert!(close(s.p99, 990.0), "{s:?}");
        assert!(close(s.p999, 999.0), "{s:?}");
        assert!(close(s.max, 1000.0), "{s:?}");
    }

    #[test]
    fn empty_summary_is_nulls() {
        let s = LatencyHistogram::new().summary();
        assert_eq!(s, LatencySummary::empty());
        let json = serde_json::to_value(s).unwrap();
        for key in ["min", "avg", "p50", "p99", "p999", "max"] {
            assert!(json[key].is_null(), "{key}");
        }
        assert_eq!(json["count"], 0);
        assert_eq!(json.as_object().unwrap().len(), 7);
        let line = cyclictest_line("empty", &s);
        assert!(line.ends_with("(n=0)"), "{line}");
    }

    #[test]
    fn zero_and_huge_values_do_not_panic() {
        let mut h = LatencyHistogram::new();
        h.record(0);
        h.record(u64::MAX);
        h.record(HIGHEST_NS * 10);
        let s = h.summary();
        assert_eq!(s.count, 3);
        assert_eq!(s.min, Some(0.0));
        assert!(s.max.unwrap() >= HIGHEST_NS as f64 / 1000.0);
    }

    #[test]
    fn add_and_reset() {
        let mut a = LatencyHistogram::new();
        let mut b = LatencyHistogram::new();
        a.record(1000);
        b.record(2000);
        a.add(&b);
        assert_eq!(a.count(), 2);
        a.reset();
        assert_eq!(a.count(), 0);
    }

    #[test]
    fn cyclictest_line_format() {
        let s = LatencySummary {
            min: Some(12.3),
            avg: Some(20.1),
            p50: Some(18.0),
            p99: Some(55.2),
            p999: Some(175.0),
            max: Some(2521.0),
            count: 60000,
        };
        assert_eq!(
            cyclictest_line("round trip", &s),
            "round trip           min    12.3 avg    20.1 p50    18.0 p99    55.2 p99.9   175.0 max  2521.0 us  (n=60000)"
        );
    }

    #[test]
    fn interval_log_round_trips() {
        let start = SystemTime::UNIX_EPOCH + Duration::from_secs(1_700_000_000);
        let mut log = IntervalLog::new(Vec::new(), start, "bridge test").unwrap();
        let mut h = LatencyHistogram::new();
        for v in [1_000, 2_000, 3_000] {
            h.record(v);
        }
        log.write_interval(&h, 0, 1_000_000_000, None).unwrap();
        h.record(5_000_000);
        log.write_interval(&h, 1_000_000_000, 1_000_000_000, Some("rtt"))
            .unwrap();
        assert!(log.write_interval(&h, 0, 1, Some("bad tag")).is_err());
        log.write_comment("end").unwrap();
        let bytes = log.into_inner().unwrap();
        let text = String::from_utf8(bytes.clone()).unwrap();
        assert!(text.starts_with("#bridge test\n#[Histogram log format version 1.3]\n"));
        assert!(text.contains("#[BaseTime: 1700000000.000 (seconds since epoch)]"));

        let mut intervals = Vec::new();
        for entry in IntervalLogIterator::new(&bytes) {
            if let LogEntry::Interval(i) = entry.unwrap() {
                intervals.push(i);
            }
        }
        assert_eq!(intervals.len(), 2);
        assert_eq!(intervals[1].tag().map(|t| t.as_str()), Some("rtt"));
        assert_eq!(intervals[1].start_timestamp(), Duration::from_secs(1));
        let decoded: Histogram<u64> = Deserializer::new()
            .deserialize(&mut base64_decode(intervals[1].encoded_histogram()).as_slice())
            .unwrap();
        assert_eq!(decoded.len(), 4);
    }

    /// Minimal standard base64 decoder for the test (the crate has no base64 dependency).
    fn base64_decode(s: &str) -> Vec<u8> {
        const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut out = Vec::new();
        let (mut acc, mut bits) = (0u32, 0u32);
        for c in s.bytes().filter(|&c| c != b'=') {
            let v = ALPHABET.iter().position(|&a| a == c).unwrap() as u32;
            acc = (acc << 6) | v;
            bits += 6;
            if bits >= 8 {
                bits -= 8;
                out.push((acc >> bits) as u8);
                acc &= (1 << bits) - 1;
            }
        }
        out
    }
}
