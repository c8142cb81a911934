//! Fuzz-style inputs for the "bad input never panics" tests of every reader of outside data
//! (issue 15, part 7), on stable Rust with proptest. Each crate's test includes this file with
//! `#[path = ".../io/tests/support/fuzz.rs"] mod fuzz;`.
//!
//! An [`Input`] turns a seed file (a real sample, see `grasp_io::sample_data`) into the bytes
//! a reader gets: a truncation at a random length, a few random edits (byte flips, overwrites
//! with boundary values such as `0xFFFFFFFF`, insertions of bytes or of tokens like `nan` and
//! `99999999999`, deletions), or fully random bytes. Edit positions favour the first and last
//! 512 bytes, where headers and footers (PNG/TIFF/MAT/NPY headers, Parquet footers) live.
//! Every input is plain data (`Debug` prints a literal that rebuilds it), so a failing case is
//! kept as a regression test by pasting it.
//!
//! [`check`] runs the reader under `catch_unwind`: a panic fails the case with the input, the
//! panic message and a copy of the bytes under the temp folder; an `Err` must name the file.
//! The case count is [`config`]'s default unless `PROPTEST_CASES` is set. A [`Target`] is a
//! folder holding one item (the files a reader needs) whose seed files are replaced in turn
//! by the inputs' bytes, read, and put back.
#![allow(dead_code)]

use std::fmt::Display;
use std::fs;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError};

/// One edit of a seed's bytes. Positions past the end are clamped to it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Edit {
    /// `bytes[at] ^= xor` (`xor` ≠ 0).
    Flip { at: usize, xor: u8 },
    /// Overwrites `bytes[at..]` with `with` (as far as the file goes).
    Overwrite { at: usize, with: Vec<u8> },
    /// Inserts `bytes` before `at`.
    Insert { at: usize, bytes: Vec<u8> },
    /// Removes `len` bytes from `at`.
    Delete { at: usize, len: usize },
}

/// The bytes a reader gets, made from a seed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    /// The seed unchanged (a baseline: a real sample must read).
    Seed,
    /// The seed's first `n` bytes.
    Truncate(usize),
    /// The seed with the edits applied in order.
    Edits(Vec<Edit>),
    /// Bytes unrelated to the seed (random ones, or a file made by hand).
    Random(Vec<u8>),
}

impl Input {
    /// The bytes of this input for `seed`.
    pub fn apply(&self, seed: &[u8]) -> Vec<u8> {
        match self {
            Input::Seed => seed.to_vec(),
            Input::Truncate(n) => seed[..(*n).min(seed.len())].to_vec(),
            Input::Random(bytes) => bytes.clone(),
            Input::Edits(edits) => {
                let mut b = seed.to_vec();
                for e in edits {
                    match e {
                        Edit::Flip { at, xor } => {
                            if let Some(v) = b.get_mut(*at) {
                                *v ^= xor;
                            }
                        }
                        Edit::Overwrite { at, with } => {
                            for (v, w) in b.iter_mut().skip(*at).zip(with) {
                                *v = *w;
                            }
                        }
                        Edit::Insert { at, bytes } => {
                            let at = (*at).min(b.len());
                            b.splice(at..at, bytes.iter().copied());
                        }
                        Edit::Delete { at, len } => {
                            let at = (*at).min(b.len());
                            let end = at.saturating_add(*len).min(b.len());
                            b.drain(at..end);
                        }
                    }
                }
                b
            }
        }
    }
}

/// Tokens worth inserting into text and binary formats alike.
const TOKENS: &[&[u8]] = &[
    b"nan",
    b"NaN NaN",
    b"inf",
    b"-1",
    b"0",
    b"1e309",
    b"99999999999",
    b"18446744073709551616",
    b"-2147483648",
    b";",
    b" ",
    b"\n",
    b"\r\n",
    b"\0",
    b"\xff\xfe",
    b"\xc3\x28",
    b"<",
    b"/>",
    b"\"",
    b"'",
    b"&amp;",
    b"{",
    b"[",
    b"- ",
    b": ",
    b"*a",
    b"&a ",
    b"<<: *a",
    b"!!binary",
];

/// Boundary values for binary length, offset and dimension fields (little and big endian).
const BOUNDARY: &[&[u8]] = &[
    &[0x00, 0x00, 0x00, 0x00],
    &[0xff, 0xff, 0xff, 0xff],
    &[0xff, 0xff, 0xff, 0x7f],
    &[0x7f, 0xff, 0xff, 0xff],
    &[0x00, 0x00, 0x00, 0x80],
    &[0x80, 0x00, 0x00, 0x00],
    &[0x01, 0x00, 0x00, 0x00],
    &[0x00, 0x00, 0x01, 0x00],
    &[0xff, 0xff],
    &[0x00, 0x00],
    &[0x00, 0x80],
    &[0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x7f],
];

/// A position in `0..=len`, half the time in the first or last 512 bytes.
fn position(len: usize) -> BoxedStrategy<usize> {
    let edge = len.min(512);
    prop_oneof![
        2 => 0..=edge,
        1 => (len - edge)..=len,
        2 => 0..=len,
    ]
    .boxed()
}

fn edit(len: usize) -> BoxedStrategy<Edit> {
    prop_oneof![
        4 => (position(len), 1..=255u8).prop_map(|(at, xor)| Edit::Flip { at, xor }),
        2 => (position(len), prop::sample::select(BOUNDARY))
            .prop_map(|(at, with)| Edit::Overwrite { at, with: with.to_vec() }),
        1 => (position(len), prop::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(at, with)| Edit::Overwrite { at, with }),
        2 => (position(len), prop::sample::select(TOKENS))
            .prop_map(|(at, t)| Edit::Insert { at, bytes: t.to_vec() }),
        1 => (position(len), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, bytes)| Edit::Insert { at, bytes }),
        2 => (position(len), 1..64usize).prop_map(|(at, len)| Edit::Delete { at, len }),
    ]
    .boxed()
}

/// Inputs made from a seed of `len` bytes: truncations, 1–8 edits, or random bytes.
pub fn input(len: usize) -> BoxedStrategy<Input> {
    prop_oneof![
        3 => position(len).prop_map(Input::Truncate),
        6 => prop::collection::vec(edit(len), 1..=8).prop_map(Input::Edits),
        1 => prop::collection::vec(any::<u8>(), 0..2048).prop_map(Input::Random),
    ]
    .boxed()
}

/// An input for one of several seeds (by index), given their lengths.
pub fn seeded(lens: Vec<usize>) -> BoxedStrategy<(usize, Input)> {
    (0..lens.len())
        .prop_flat_map(move |i| (Just(i), input(lens[i])))
        .boxed()
}

/// The proptest config of a fuzz test: `default_cases` cases unless `PROPTEST_CASES` says
/// otherwise. No regressions file: a failing input goes into the test as a regression case.
pub fn config(default_cases: u32) -> Config {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(default_cases);
    Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    }
}

/// Runs `case(seed index, input)` over [`seeded`] inputs for seeds of the given lengths
/// ([`config`]`(default_cases)` cases); panics with the shrunk failing input. Prints the
/// case count and the time taken to stderr.
pub fn run(
    what: &str,
    default_cases: u32,
    lens: Vec<usize>,
    case: impl Fn(usize, &Input) -> Result<(), TestCaseError>,
) {
    let config = config(default_cases);
    let cases = config.cases;
    let start = std::time::Instant::now();
    let mut runner = proptest::test_runner::TestRunner::new(config);
    if let Err(e) = runner.run(&seeded(lens), |(seed, input)| case(seed, &input)) {
        panic!("{what}: {e}");
    }
    eprintln!(
        "fuzz {what}: {cases} cases in {:.2} s",
        start.elapsed().as_secs_f64()
    );
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(non-string panic payload)".to_owned())
}

/// Where a panicking input's bytes are kept for a look: `<temp>/grasp-fuzz/<what>-<hash>.bin`.
fn keep(what: &str, bytes: &[u8]) -> PathBuf {
    // FNV-1a: a stable name without a hashing dependency.
    let hash = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    let dir = std::env::temp_dir().join("grasp-fuzz");
    let what: String = what
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let path = dir.join(format!("{what}-{hash:016x}.bin"));
    let _ = std::fs::create_dir_all(&dir).and_then(|()| std::fs::write(&path, bytes));
    path
}

/// Runs `read` (which reads the file that holds `bytes`) under `catch_unwind`. Fails the case
/// when it panics, or when it returns an error whose message (`{}`) contains none of `names`
/// (the file's path or name; a reader that checks one file against another may name either).
pub fn check<T, E: Display>(
    what: &str,
    input: &Input,
    bytes: &[u8],
    names: &[&str],
    read: impl FnOnce() -> Result<T, E>,
) -> Result<(), TestCaseError> {
    match catch_unwind(AssertUnwindSafe(read)) {
        Ok(Ok(_)) => Ok(()),
        Ok(Err(e)) => {
            let message = e.to_string();
            if names.iter().any(|n| message.contains(n)) {
                Ok(())
            } else {
                Err(TestCaseError::fail(format!(
                    "{what}: the error does not name the file (any of {names:?}): {message}\n\
                     input: {input:?}"
                )))
            }
        }
        Err(payload) => Err(TestCaseError::fail(format!(
            "{what}: the reader panicked: {}\ninput: {input:?}\n({} bytes, kept in {})",
            panic_message(payload.as_ref()),
            bytes.len(),
            keep(what, bytes).display()
        ))),
    }
}

/// A folder holding one item, and the files of it that get fuzzed.
pub struct Target {
    what: &'static str,
    dir: tempfile::TempDir,
    /// (file the bytes go to, relative to `dir`; its seed bytes), one per seed.
    seeds: Vec<(PathBuf, Vec<u8>)>,
    /// Other files an error may name: the readers check some files against others (a depth
    /// image's size against the rgb image's), and blame the one that does not match.
    also: Vec<String>,
    read: Box<Reader>,
}

/// A reader under test: (the item's folder, the fuzzed file) → `Ok` or the error's message.
pub type Reader = dyn Fn(&Path, &Path) -> Result<(), String>;

impl Target {
    pub fn new(
        what: &'static str,
        read: impl Fn(&Path, &Path) -> Result<(), String> + 'static,
    ) -> Target {
        Target {
            what,
            dir: tempfile::tempdir().unwrap(),
            seeds: Vec::new(),
            also: Vec::new(),
            read: Box::new(read),
        }
    }

    /// Adds a seed: its inputs' bytes go to `rel`. The first seed of a file is also what the
    /// file holds between cases (written now); later seeds of the same file only feed inputs.
    pub fn seed(mut self, rel: &str, bytes: Vec<u8>) -> Target {
        if self.base(Path::new(rel)).is_none() {
            let path = self.dir.path().join(rel);
            fs::create_dir_all(path.parent().unwrap()).unwrap();
            fs::write(&path, &bytes).unwrap();
        }
        self.seeds.push((rel.into(), bytes));
        self
    }

    /// What `rel` holds between cases: its first seed.
    fn base(&self, rel: &Path) -> Option<&[u8]> {
        self.seeds
            .iter()
            .find(|(r, _)| r == rel)
            .map(|(_, b)| b.as_slice())
    }

    /// A file of the item that is not fuzzed here (written now).
    pub fn file(self, rel: &str, bytes: &[u8]) -> Target {
        let path = self.dir.path().join(rel);
        fs::create_dir_all(path.parent().unwrap()).unwrap();
        fs::write(&path, bytes).unwrap();
        self
    }

    /// The item's folder.
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// Seed `seed`'s bytes.
    pub fn seed_bytes(&self, seed: usize) -> Vec<u8> {
        self.seeds[seed].1.clone()
    }

    /// Other file names (or paths) an error may name instead of the fuzzed file's.
    pub fn also(mut self, names: &[&str]) -> Target {
        self.also.extend(names.iter().map(|n| (*n).to_owned()));
        self
    }

    /// One case: the input's bytes in place of seed `seed`'s file, read, then the file's base
    /// content back.
    pub fn case(&self, seed: usize, input: &Input) -> Result<(), TestCaseError> {
        let (rel, original) = &self.seeds[seed];
        let bytes = input.apply(original);
        let path = self.dir.path().join(rel);
        fs::write(&path, &bytes).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let mut names = vec![name.as_str()];
        names.extend(self.also.iter().map(String::as_str));
        let result = check(self.what, input, &bytes, &names, || {
            (self.read)(self.dir.path(), &path)
        });
        fs::write(&path, self.base(rel).unwrap_or(original)).unwrap();
        result
    }

    pub fn fuzz(&self, default_cases: u32) {
        let lens = self.seeds.iter().map(|(_, b)| b.len()).collect();
        run(self.what, default_cases, lens, |seed, input| {
            self.case(seed, input)
        });
    }

    /// Every seed as it is reads without an error (the item is set up right).
    pub fn seeds_read(&self) {
        self.first_seeds_read(self.seeds.len());
    }

    /// The first `n` seeds read without an error.
    pub fn first_seeds_read(&self, n: usize) {
        for seed in 0..n {
            let (rel, original) = &self.seeds[seed];
            let path = self.dir.path().join(rel);
            fs::write(&path, original).unwrap();
            let result = (self.read)(self.dir.path(), &path);
            fs::write(&path, self.base(rel).unwrap_or(original)).unwrap();
            if let Err(e) = result {
                panic!(
                    "{}: seed {seed} ({}) does not read: {e}",
                    self.what,
                    rel.display()
                );
            }
        }
    }

    /// A fixed (regression) input for seed `seed`.
    pub fn regression(&self, seed: usize, input: &Input) {
        if let Err(e) = self.case(seed, input) {
            panic!("{e}");
        }
    }
}
