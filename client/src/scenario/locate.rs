//! Source positions in a scenario file: the line of a key path, and a scan that rejects NaN and
//! infinite floats anywhere in the document (TOML allows `nan` and `inf`; no scenario value may be one).

use toml::de::{DeTable, DeValue};

/// Finds the line of a key path in the scenario's source text.
#[derive(Debug, Clone)]
pub struct Locator {
    source: String,
}

/// A non-finite float found in the document.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NonFinite {
    /// Dotted key path, array indices in brackets (e.g. `formation.offsets[1][2]`).
    pub key: String,
    /// 1-based line.
    pub line: usize,
    /// The literal as written.
    pub literal: String,
}

impl Locator {
    /// A locator over `source` (the whole file).
    pub fn new(source: &str) -> Self {
        Self { source: source.to_owned() }
    }

    /// The 1-based line of the value at `path` (a dotted key path; a missing tail resolves to the
    /// deepest key that exists, so a section-level error still points near its cause). None when
    /// not even the first key exists.
    pub fn line_of(&self, path: &str) -> Option<usize> {
        let doc = DeTable::parse(&self.source).ok()?;
        let mut table = doc.get_ref();
        let mut found = None;
        for part in path.split('.') {
            let name = part.split('[').next().unwrap_or(part);
            let Some((key, value)) = table.iter().find(|(k, _)| k.get_ref().as_ref() == name) else {
                break;
            };
            found = Some(key.span().start);
            match value.get_ref() {
                DeValue::Table(t) => table = t,
                _ => break,
            }
        }
        found.map(|offset| self.line_at(offset))
    }

    /// The first NaN or infinite float in the document, if any.
    pub fn first_non_finite(&self) -> Option<NonFinite> {
        let doc = DeTable::parse(&self.source).ok()?;
        let mut hit = None;
        scan_table(doc.get_ref(), "", &mut |key, span, literal| {
            if hit.is_none() {
                hit = Some(NonFinite { key, line: self.line_at(span), literal: literal.to_owned() });
            }
        });
        hit
    }

    fn line_at(&self, offset: usize) -> usize {
        let end = offset.min(self.source.len());
        self.source.as_bytes()[..end].iter().filter(|&&b| b == b'\n').count() + 1
    }
}

fn scan_table(table: &DeTable<'_>, prefix: &str, hit: &mut dyn FnMut(String, usize, &str)) {
    for (key, value) in table.iter() {
        let path =
            if prefix.is_empty() { key.get_ref().to_string() } else { format!("{prefix}.{}", key.get_ref()) };
        scan_value(value.get_ref(), value.span().start, &path, hit);
    }
}

fn scan_value(value: &DeValue<'_>, offset: usize, path: &str, hit: &mut dyn FnMut(String, usize, &str)) {
    match value {
        DeValue::Float(f) => {
            let finite = f.as_str().parse::<f64>().is_ok_and(f64::is_finite);
            if !finite {
                hit(path.to_owned(), offset, f.as_str());
            }
        }
        DeValue::Table(t) => scan_table(t, path, hit),
        DeValue::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                scan_value(item.get_ref(), item.span().start, &format!("{path}[{i}]"), hit);
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str =
        "seed = 1\n\n[drone]\nomega = 3.8\nzeta = nan\n\n[formation]\noffsets = [[0.0, 1.0, inf]]\n";

    #[test]
    fn finds_lines_of_keys_and_sections() {
        let loc = Locator::new(DOC);
        assert_eq!(loc.line_of("seed"), Some(1));
        assert_eq!(loc.line_of("drone"), Some(3));
        assert_eq!(loc.line_of("drone.zeta"), Some(5));
        // A missing key resolves to its section.
        assert_eq!(loc.line_of("drone.latency"), Some(3));
        assert_eq!(loc.line_of("nothing.here"), None);
    }

    #[test]
    fn reports_the_first_non_finite_float() {
        let hit = Locator::new(DOC).first_non_finite().expect("nan present");
        assert_eq!(hit.key, "drone.zeta");
        assert_eq!(hit.line, 5);
        assert_eq!(hit.literal, "nan");
        let arr =
            Locator::new("[formation]\noffsets = [[0.0, 1.0, -inf]]\n").first_non_finite().expect("inf");
        assert_eq!(arr.key, "formation.offsets[0][2]");
        assert_eq!(arr.line, 2);
        assert!(Locator::new("a = 1.0\n").first_non_finite().is_none());
    }
}
