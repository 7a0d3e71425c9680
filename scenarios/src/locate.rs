//! Finds where a field path sits in a JSON text, so that every scenario error, from the
//! parser or from validation, can name the line and column.
//!
//! A small scanner, not a parser: it assumes the text is JSON that serde_json accepted up to
//! the point of interest and walks only the path asked for.

/// One step of a path into a JSON document.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Segment {
    /// An object member.
    Key(String),
    /// An array element.
    Index(usize),
}

/// A path into a JSON document, displayed as `axes.A.plant.dynamics.j0_kg_m2` or `runs[2].dj`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct FieldPath(pub Vec<Segment>);

impl FieldPath {
    /// The root.
    pub fn root() -> Self {
        Self(Vec::new())
    }

    /// This path extended by an object key.
    pub fn key(&self, k: impl Into<String>) -> Self {
        let mut v = self.0.clone();
        v.push(Segment::Key(k.into()));
        Self(v)
    }

    /// This path extended by an array index.
    pub fn index(&self, i: usize) -> Self {
        let mut v = self.0.clone();
        v.push(Segment::Index(i));
        Self(v)
    }

    /// This path extended by a relative path such as `dynamics.motor.resistance_ohm` or
    /// `plateaus[1].start_s`.
    pub fn dotted(&self, rel: &str) -> Self {
        let mut p = self.clone();
        for part in rel.split('.').filter(|s| !s.is_empty()) {
            let mut pieces = part.split('[');
            if let Some(key) = pieces.next().filter(|k| !k.is_empty()) {
                p = p.key(key);
            }
            for idx in pieces {
                match idx.trim_end_matches(']').parse() {
                    Ok(n) => p = p.index(n),
                    Err(_) => p = p.key(idx),
                }
            }
        }
        p
    }
}

impl std::fmt::Display for FieldPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_empty() {
            return f.write_str("(document root)");
        }
        for (i, seg) in self.0.iter().enumerate() {
            match seg {
                Segment::Key(k) if i == 0 => write!(f, "{k}")?,
                Segment::Key(k) => write!(f, ".{k}")?,
                Segment::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

/// 1-based line and column of a byte offset.
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text.as_bytes()[..offset.min(text.len())];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let col = before.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
    (line, col)
}

/// Byte offset of the deepest point of `path` found in `text`: the key of the last object
/// member reached (so an error points at the field's name), or the element of the last array
/// index reached. Returns the offset of the deepest prefix found when the full path is not
/// there (for example a missing field: the object that lacks it).
pub fn locate(text: &str, path: &FieldPath) -> usize {
    let mut c = Cursor {
        s: text.as_bytes(),
        i: 0,
    };
    c.ws();
    let mut found = c.i;
    for seg in &path.0 {
        match seg {
            Segment::Key(k) => match c.member(k) {
                Some(key_at) => found = key_at,
                None => return found,
            },
            Segment::Index(n) => match c.element(*n) {
                Some(at) => found = at,
                None => return found,
            },
        }
    }
    found
}

/// A key that appears twice in one JSON object.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DuplicateKey {
    /// The path of the second occurrence (the object's path and the key).
    pub path: FieldPath,
    /// Byte offset of the first occurrence's key.
    pub first_at: usize,
    /// Byte offset of the second occurrence's key.
    pub second_at: usize,
}

/// The first key that appears twice in one object, at any depth, in document order.
///
/// serde_json keeps the last of two equal keys of a map (and a `Value` does the same), so a
/// duplicate is invisible after parsing: this scans the text itself. Keys are compared
/// decoded (`"a\u0062"` equals `"ab"`). The scan stops quietly at the first malformed
/// token: the parser reports those.
pub fn find_duplicate_key(text: &str) -> Option<DuplicateKey> {
    let mut c = Cursor {
        s: text.as_bytes(),
        i: 0,
    };
    let mut found = None;
    c.dup_value(&FieldPath::root(), &mut found, 0);
    found
}

/// The deepest nesting the scanner follows (serde_json itself refuses more than 128 levels).
const MAX_DEPTH: usize = 256;

struct Cursor<'a> {
    s: &'a [u8],
    i: usize,
}

impl Cursor<'_> {
    fn peek(&self) -> Option<u8> {
        self.s.get(self.i).copied()
    }

    fn ws(&mut self) {
        while matches!(self.peek(), Some(b' ' | b'\n' | b'\r' | b'\t')) {
            self.i += 1;
        }
    }

    fn eat(&mut self, b: u8) -> Option<()> {
        self.ws();
        (self.peek() == Some(b)).then(|| self.i += 1)
    }

    /// Reads a string; returns its raw (undecoded) contents.
    fn string(&mut self) -> Option<&[u8]> {
        self.eat(b'"')?;
        let start = self.i;
        loop {
            match self.peek()? {
                b'\\' => self.i += 2,
                b'"' => {
                    let raw = &self.s[start..self.i];
                    self.i += 1;
                    return Some(raw);
                }
                _ => self.i += 1,
            }
        }
    }

    /// Skips one value; `None` on a token that cannot start one (a stray or mismatched `]` or
    /// `}`), at the end of the text, or past [`MAX_DEPTH`] levels of nesting. Every `Some`
    /// has moved the cursor forward, so the callers' loops always end.
    fn skip_value(&mut self) -> Option<()> {
        self.skip_value_at(0)
    }

    fn skip_value_at(&mut self, depth: usize) -> Option<()> {
        self.ws();
        match self.peek()? {
            b'"' => self.string().map(|_| ()),
            open @ (b'{' | b'[') => {
                if depth >= MAX_DEPTH {
                    return None;
                }
                let close = if open == b'{' { b'}' } else { b']' };
                self.i += 1;
                loop {
                    self.ws();
                    match self.peek()? {
                        c if c == close => {
                            self.i += 1;
                            return Some(());
                        }
                        b',' | b':' => self.i += 1,
                        _ => self.skip_value_at(depth + 1)?,
                    }
                }
            }
            _ => {
                let start = self.i;
                while !matches!(
                    self.peek(),
                    None | Some(b',' | b'}' | b']' | b':' | b' ' | b'\n' | b'\r' | b'\t')
                ) {
                    self.i += 1;
                }
                (self.i > start).then_some(())
            }
        }
    }

    /// Walks the value at the cursor, recording the first duplicate key in `found`; `None`
    /// when the text is malformed, nested past [`MAX_DEPTH`] (serde_json then names the
    /// error), or a duplicate was found (the walk then stops).
    fn dup_value(
        &mut self,
        path: &FieldPath,
        found: &mut Option<DuplicateKey>,
        depth: usize,
    ) -> Option<()> {
        self.ws();
        if depth >= MAX_DEPTH && matches!(self.peek(), Some(b'{' | b'[')) {
            return None;
        }
        match self.peek()? {
            b'{' => {
                self.i += 1;
                let mut seen: Vec<(String, usize)> = Vec::new();
                loop {
                    self.ws();
                    if self.peek()? == b'}' {
                        self.i += 1;
                        return Some(());
                    }
                    let key_at = self.i;
                    let raw = self.string()?;
                    let raw = std::str::from_utf8(raw).ok()?;
                    let key: String = serde_json::from_str(&format!("\"{raw}\"")).ok()?;
                    if let Some((_, first_at)) = seen.iter().find(|(k, _)| *k == key) {
                        *found = Some(DuplicateKey {
                            path: path.key(key),
                            first_at: *first_at,
                            second_at: key_at,
                        });
                        return None;
                    }
                    self.eat(b':')?;
                    self.dup_value(&path.key(key.clone()), found, depth + 1)?;
                    seen.push((key, key_at));
                    self.ws();
                    match self.peek()? {
                        b',' => self.i += 1,
                        b'}' => {}
                        _ => return None,
                    }
                }
            }
            b'[' => {
                self.i += 1;
                let mut n = 0;
                loop {
                    self.ws();
                    if self.peek()? == b']' {
                        self.i += 1;
                        return Some(());
                    }
                    self.dup_value(&path.index(n), found, depth + 1)?;
                    n += 1;
                    self.ws();
                    match self.peek()? {
                        b',' => self.i += 1,
                        b']' => {}
                        _ => return None,
                    }
                }
            }
            _ => self.skip_value(),
        }
    }

    /// Moves to the value of member `key` of the object at the cursor; returns the key's offset.
    fn member(&mut self, key: &str) -> Option<usize> {
        self.eat(b'{')?;
        loop {
            self.ws();
            if self.peek()? == b'}' {
                return None;
            }
            let key_at = self.i;
            let k = self.string()?;
            let hit = k == key.as_bytes();
            self.eat(b':')?;
            self.ws();
            if hit {
                return Some(key_at);
            }
            self.skip_value()?;
            self.ws();
            if self.peek()? == b',' {
                self.i += 1;
            }
        }
    }

    /// Moves to element `n` of the array at the cursor; returns its offset.
    fn element(&mut self, n: usize) -> Option<usize> {
        self.eat(b'[')?;
        for _ in 0..n {
            self.skip_value()?;
            self.eat(b',')?;
        }
        self.ws();
        (self.peek()? != b']').then_some(self.i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str =
        "{\n  \"a\": 1,\n  \"b\": {\"c\": [10, {\"d\": \"x\\\"y\"}, 30]},\n  \"e\": true\n}\n";

    #[test]
    fn finds_keys_and_elements() {
        let p = FieldPath::root().key("b").key("c").index(1).key("d");
        assert_eq!(p.to_string(), "b.c[1].d");
        let at = locate(DOC, &p);
        assert_eq!(&DOC[at..at + 3], "\"d\"");
        assert_eq!(line_column(DOC, at), (3, 20));
        let e = locate(DOC, &FieldPath::root().key("e"));
        assert_eq!(line_column(DOC, e), (4, 3));
    }

    /// Found by hil-fuzz (scenario-loader): a mismatched close inside a skipped value left
    /// the cursor in place and the scan looped for ever.
    #[test]
    fn malformed_text_ends_the_scan_instead_of_looping() {
        let b = FieldPath::root().key("b");
        for text in [
            "{\"a\": {]}, \"b\": 1}",
            "{\"a\": [}], \"b\": 1}",
            "{\"a\": [1, }, \"b\": 1}",
            "{\"a\": {\"x\": ]}, \"b\": 1}",
            "{\"a\": [[[[[[",
            "{\"a\": ]",
        ] {
            assert!(locate(text, &b) <= text.len(), "{text}");
            let _ = find_duplicate_key(text);
        }
        let deep = format!(
            "{{\"a\": {}1{}, \"b\": 2}}",
            "[".repeat(100_000),
            "]".repeat(100_000)
        );
        assert_eq!(
            locate(&deep, &b),
            0,
            "past MAX_DEPTH the scan gives up at the root"
        );
    }

    #[test]
    fn missing_member_falls_back_to_deepest_prefix() {
        let at = locate(DOC, &FieldPath::root().key("b").key("zzz"));
        assert_eq!(line_column(DOC, at), (3, 3));
        assert_eq!(locate(DOC, &FieldPath::root()), 0);
    }

    #[test]
    fn finds_duplicate_keys_at_any_depth() {
        assert_eq!(find_duplicate_key(DOC), None);
        let t = "{\"a\": 1, \"b\": [{\"c\": 1, \"d\": {}, \"c\": 2}]}";
        let d = find_duplicate_key(t).unwrap();
        assert_eq!(d.path.to_string(), "b[0].c");
        assert_eq!(&t[d.first_at..d.first_at + 3], "\"c\"");
        assert_eq!(&t[d.second_at..d.second_at + 7], "\"c\": 2}");
        // Compared decoded: an escaped key equals its plain spelling.
        let d = find_duplicate_key("{\"ab\": 1, \"a\\u0062\": 2}").unwrap();
        assert_eq!(d.path.to_string(), "ab");
        // The same key in two objects is no duplicate; malformed text is left to the parser.
        assert_eq!(
            find_duplicate_key("{\"x\": {\"a\": 1}, \"y\": {\"a\": 1}}"),
            None
        );
        assert_eq!(find_duplicate_key("{\"a\": 1,, \"a\": 2}"), None);
    }

    #[test]
    fn dotted_paths_extend() {
        let p = FieldPath::root()
            .key("axes")
            .key("A")
            .dotted("plant.dynamics.j0_kg_m2");
        assert_eq!(p.to_string(), "axes.A.plant.dynamics.j0_kg_m2");
        let q = FieldPath::root().key("r").dotted("plateaus[1].start_s");
        assert_eq!(q.0[2], Segment::Index(1));
        assert_eq!(q.to_string(), "r.plateaus[1].start_s");
    }
}
