//! Source positions for validation errors: a small, forgiving RON reader that maps paths such
//! as `types[1].route[2]` to the line and column where that value starts.
//!
//! The `ron` crate checks the syntax and builds the values but keeps no positions; this reader
//! runs only on text that `ron` accepted, and falls back to the nearest enclosing value when a
//! path does not resolve.

/// A 1-based line and column.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Pos {
    pub line: usize,
    pub col: usize,
}

/// One step of a path into the document.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Seg {
    Field(&'static str),
    Index(usize),
    /// A map entry's value, by its string key.
    Key(String),
}

/// A path from the document root.
pub type Path = Vec<Seg>;

#[derive(Debug)]
struct Node {
    pos: Pos,
    kind: Kind,
}

#[derive(Debug)]
enum Kind {
    Fields(Vec<(String, Node)>),
    Items(Vec<Node>),
    Map(Vec<(Node, String, Node)>),
    Atom,
}

/// A parsed document that answers position queries.
#[derive(Debug)]
pub struct Locator {
    root: Option<Node>,
}

impl Locator {
    pub fn new(src: &str) -> Locator {
        let mut r = Reader { s: src.as_bytes(), i: 0, line: 1, col: 1 };
        r.skip_attributes();
        Locator { root: r.value(0) }
    }

    /// The position of the value at `path`, or of its deepest resolvable ancestor.
    pub fn locate(&self, path: &[Seg]) -> Option<Pos> {
        let mut node = self.root.as_ref()?;
        for seg in path {
            let next = match (&node.kind, seg) {
                (Kind::Fields(fs), Seg::Field(name)) => fs.iter().find(|(n, _)| n == name).map(|(_, v)| v),
                (Kind::Items(items), Seg::Index(i)) => items.get(*i),
                // A single value standing where a list was expected (e.g. a route step).
                (Kind::Atom, Seg::Index(0)) => Some(node),
                (Kind::Map(entries), Seg::Key(k)) => {
                    entries.iter().find(|(_, key, _)| key == k).map(|(_, _, v)| v)
                }
                (Kind::Map(entries), Seg::Index(i)) => entries.get(*i).map(|(kn, _, _)| kn),
                // `Some(x)` or a newtype wrapper: look inside.
                (Kind::Items(items), Seg::Field(_)) if items.len() == 1 => match &items[0].kind {
                    Kind::Fields(fs) => match seg {
                        Seg::Field(name) => fs.iter().find(|(n, _)| n == name).map(|(_, v)| v),
                        _ => None,
                    },
                    _ => None,
                },
                _ => None,
            };
            match next {
                Some(n) => node = n,
                None => break,
            }
        }
        Some(node.pos)
    }
}

struct Reader<'a> {
    s: &'a [u8],
    i: usize,
    line: usize,
    col: usize,
}

const MAX_DEPTH: usize = 128;

impl Reader<'_> {
    fn peek(&self) -> Option<u8> {
        self.s.get(self.i).copied()
    }

    fn bump(&mut self) -> Option<u8> {
        let c = self.peek()?;
        self.i += 1;
        if c == b'\n' {
            self.line += 1;
            self.col = 1;
        } else if c & 0xC0 != 0x80 {
            // Count characters, not UTF-8 continuation bytes.
            self.col += 1;
        }
        Some(c)
    }

    fn pos(&self) -> Pos {
        Pos { line: self.line, col: self.col }
    }

    fn skip_ws(&mut self) {
        loop {
            match self.peek() {
                Some(c) if c.is_ascii_whitespace() => {
                    self.bump();
                }
                Some(b'/') if self.s.get(self.i + 1) == Some(&b'/') => {
                    while let Some(c) = self.peek() {
                        if c == b'\n' {
                            break;
                        }
                        self.bump();
                    }
                }
                Some(b'/') if self.s.get(self.i + 1) == Some(&b'*') => {
                    self.bump();
                    self.bump();
                    let mut depth = 1;
                    while depth > 0 {
                        match self.bump() {
                            None => return,
                            Some(b'*') if self.peek() == Some(b'/') => {
                                self.bump();
                                depth -= 1;
                            }
                            Some(b'/') if self.peek() == Some(b'*') => {
                                self.bump();
                                depth += 1;
                            }
                            _ => {}
                        }
                    }
                }
                _ => return,
            }
        }
    }

    fn skip_attributes(&mut self) {
        loop {
            self.skip_ws();
            if self.peek() == Some(b'#') {
                while let Some(c) = self.bump() {
                    if c == b']' {
                        break;
                    }
                }
            } else {
                return;
            }
        }
    }

    fn ident(&mut self) -> String {
        let start = self.i;
        while let Some(c) = self.peek() {
            if c.is_ascii_alphanumeric() || c == b'_' || c == b'#' && self.i == start + 1 {
                self.bump();
            } else {
                break;
            }
        }
        String::from_utf8_lossy(&self.s[start..self.i]).into_owned()
    }

    fn string(&mut self) -> String {
        // At the opening quote.
        self.bump();
        let mut out = Vec::new();
        while let Some(c) = self.bump() {
            match c {
                b'"' => break,
                b'\\' => {
                    if let Some(e) = self.bump() {
                        out.push(e);
                    }
                }
                _ => out.push(c),
            }
        }
        String::from_utf8_lossy(&out).into_owned()
    }

    fn value(&mut self, depth: usize) -> Option<Node> {
        if depth > MAX_DEPTH {
            return None;
        }
        self.skip_ws();
        let pos = self.pos();
        let c = self.peek()?;
        let kind = match c {
            b'"' => {
                self.string();
                Kind::Atom
            }
            b'[' => {
                self.bump();
                Kind::Items(self.items(b']', depth))
            }
            b'{' => {
                self.bump();
                Kind::Map(self.map(depth))
            }
            b'(' => {
                self.bump();
                self.parens(depth)
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let name = self.ident();
                if name == "r" || name.starts_with("r#") {
                    // Raw string: skip to its closing quote and hashes.
                    let hashes = self.s[self.i..].iter().take_while(|&&b| b == b'#').count();
                    for _ in 0..hashes {
                        self.bump();
                    }
                    if self.peek() == Some(b'"') {
                        self.bump();
                        loop {
                            match self.bump() {
                                None => break,
                                Some(b'"') if self.s[self.i..].iter().take(hashes).all(|&b| b == b'#') => {
                                    for _ in 0..hashes {
                                        self.bump();
                                    }
                                    break;
                                }
                                _ => {}
                            }
                        }
                    }
                    Kind::Atom
                } else {
                    self.skip_ws();
                    if self.peek() == Some(b'(') {
                        self.bump();
                        self.parens(depth)
                    } else {
                        Kind::Atom
                    }
                }
            }
            b'\'' => {
                self.bump();
                while let Some(c) = self.bump() {
                    if c == b'\\' {
                        self.bump();
                    } else if c == b'\'' {
                        break;
                    }
                }
                Kind::Atom
            }
            _ => {
                // A number or another scalar: read until a delimiter.
                while let Some(c) = self.peek() {
                    if matches!(c, b',' | b')' | b']' | b'}' | b':') || c.is_ascii_whitespace() {
                        break;
                    }
                    self.bump();
                }
                Kind::Atom
            }
        };
        Some(Node { pos, kind })
    }

    /// After `(`: either named fields `a: 1, b: 2` or positional items.
    fn parens(&mut self, depth: usize) -> Kind {
        self.skip_ws();
        // Look ahead: an identifier followed by `:` means named fields.
        let save = (self.i, self.line, self.col);
        let is_fields = match self.peek() {
            Some(c) if c.is_ascii_alphabetic() || c == b'_' => {
                self.ident();
                self.skip_ws();
                self.peek() == Some(b':')
            }
            _ => false,
        };
        (self.i, self.line, self.col) = save;
        if !is_fields {
            return Kind::Items(self.items(b')', depth));
        }
        let mut fields = Vec::new();
        loop {
            self.skip_ws();
            match self.peek() {
                None => break,
                Some(b')') => {
                    self.bump();
                    break;
                }
                Some(b',') => {
                    self.bump();
                }
                Some(_) => {
                    let name = self.ident();
                    if name.is_empty() {
                        self.bump();
                        continue;
                    }
                    self.skip_ws();
                    if self.peek() == Some(b':') {
                        self.bump();
                    }
                    match self.value(depth + 1) {
                        Some(v) => fields.push((name, v)),
                        None => break,
                    }
                }
            }
        }
        Kind::Fields(fields)
    }

    fn items(&mut self, close: u8, depth: usize) -> Vec<Node> {
        let mut items = Vec::new();
        loop {
            self.skip_ws();
            match self.peek() {
                None => break,
                Some(c) if c == close => {
                    self.bump();
                    break;
                }
                Some(b',') => {
                    self.bump();
                }
                Some(_) => {
                    let before = self.i;
                    match self.value(depth + 1) {
                        Some(v) => items.push(v),
                        None => break,
                    }
                    if self.i == before {
                        self.bump();
                    }
                }
            }
        }
        items
    }

    fn map(&mut self, depth: usize) -> Vec<(Node, String, Node)> {
        let mut entries = Vec::new();
        loop {
            self.skip_ws();
            match self.peek() {
                None => break,
                Some(b'}') => {
                    self.bump();
                    break;
                }
                Some(b',') => {
                    self.bump();
                }
                Some(c) => {
                    let kpos = self.pos();
                    let key = if c == b'"' {
                        self.string()
                    } else {
                        let before = self.i;
                        let _ = self.value(depth + 1);
                        if self.i == before {
                            self.bump();
                        }
                        String::new()
                    };
                    self.skip_ws();
                    if self.peek() == Some(b':') {
                        self.bump();
                    }
                    match self.value(depth + 1) {
                        Some(v) => entries.push((Node { pos: kpos, kind: Kind::Atom }, key, v)),
                        None => break,
                    }
                }
            }
        }
        entries
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locates_nested_values() {
        let src = "// c\nScenario(\n  name: \"x\",\n  stations: [\n    (name: \"A\", kind: Buffer(capacity: 0)),\n  ],\n  types: [(route: [\"M1\", [\"M2\", \"M3\"]])],\n  map: {\"k\": 1.0},\n)\n";
        let loc = Locator::new(src);
        let p = |path: &[Seg]| loc.locate(path).map(|p| (p.line, p.col));
        assert_eq!(p(&[Seg::Field("name")]), Some((3, 9)));
        assert_eq!(
            p(&[Seg::Field("stations"), Seg::Index(0), Seg::Field("kind"), Seg::Field("capacity")]),
            Some((5, 40))
        );
        assert_eq!(
            p(&[Seg::Field("types"), Seg::Index(0), Seg::Field("route"), Seg::Index(1), Seg::Index(1)]),
            Some((7, 33))
        );
        assert_eq!(
            p(&[Seg::Field("types"), Seg::Index(0), Seg::Field("route"), Seg::Index(0), Seg::Index(0)]),
            Some((7, 20))
        );
        assert_eq!(p(&[Seg::Field("map"), Seg::Key("k".into())]), Some((8, 14)));
        // An unknown tail falls back to the deepest resolvable value.
        assert_eq!(p(&[Seg::Field("stations"), Seg::Index(5)]), Some((4, 13)));
    }
}
