//! How grasp's errors show their causes: each cause once.
//!
//! The rule (the Rust API guidelines': an error either shows its source in its message or
//! returns it from [`Error::source`], never both):
//!
//! - A grasp error returns its cause from `source()` and leaves it out of its own message, so
//!   anyhow's `{:#}` (what the `grasp` binary prints) and [`chain`] show every cause once, in
//!   order: `reading /ws/stages/a/MANIFEST.json: No such file or directory (os error 2)`.
//! - A library error held as a cause goes in a [`Foreign`]. Many libraries (DataFusion, Arrow,
//!   Parquet, `serde_arrow`, `image`) print their source inside their own message *and*
//!   return it from `source()`; a `Foreign` shows such an error's message once and ends the
//!   chain there. [`std::io::Error`] follows the rule and is held as it is.
//! - A message built from an error (a warning, a skip reason, a stage's failure text) is
//!   built with [`chain`], never with `{e}` or `e.to_string()` alone, which drop the causes.
//! - The few variants whose message callers keep as text alone (`IngestError`'s file errors,
//!   `SceneError::Settle`, `MeshError::Write`, `RecordError::Write`: skip reasons and failed
//!   scenes) write their cause into the message ([`foreign`], [`chain`]) and return no
//!   source: the other half of the same rule.

use std::error::Error;
use std::fmt;

/// `error` and each of its causes (the `source()` chain) joined by `": "`: what anyhow's
/// alternate form `{:#}` prints, for building a message out of an error.
pub fn chain<'a>(error: &'a (dyn Error + 'static)) -> Chain<'a> {
    Chain(error)
}

/// The [`Display`](fmt::Display) of [`chain`].
#[derive(Debug, Clone, Copy)]
pub struct Chain<'a>(&'a (dyn Error + 'static));

impl fmt::Display for Chain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut next = self.0.source();
        while let Some(cause) = next {
            write!(f, ": {cause}")?;
            next = cause.source();
        }
        Ok(())
    }
}

/// A library's error held as the cause of a grasp error (see the [module](self) docs): shown
/// as [`foreign`] shows it, with no `source()` of its own, so the chain ends here.
#[derive(Debug)]
pub struct Foreign<E>(pub E);

impl<E> Foreign<E> {
    /// The library's error.
    pub fn get(&self) -> &E {
        &self.0
    }

    pub fn into_inner(self) -> E {
        self.0
    }
}

impl<E> From<E> for Foreign<E> {
    fn from(error: E) -> Self {
        Foreign(error)
    }
}

impl<E: Error + 'static> fmt::Display for Foreign<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        foreign(&self.0).fmt(f)
    }
}

impl<E: Error + 'static> Error for Foreign<E> {}

/// A library's error, each cause once: its own message, then each cause of its `source()`
/// chain that the text so far does not already contain. A library that prints its source in
/// its own message (DataFusion's `SchemaError` does so on three levels) is shown by its message
/// alone; one that does not (an `std::io::Error` wrapping a grasp error, grasp's errors inside
/// DataFusion's `External`) gets the causes appended as [`chain`] would. This comparison of
/// messages is for errors grasp does not own; grasp's own errors never need it.
pub fn foreign<'a>(error: &'a (dyn Error + 'static)) -> ForeignDisplay<'a> {
    ForeignDisplay(error)
}

/// The [`Display`](fmt::Display) of [`foreign`].
#[derive(Debug, Clone, Copy)]
pub struct ForeignDisplay<'a>(&'a (dyn Error + 'static));

impl fmt::Display for ForeignDisplay<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut text = self.0.to_string();
        let mut next = self.0.source();
        while let Some(cause) = next {
            let message = cause.to_string();
            if !text.contains(&message) {
                text.push_str(": ");
                text.push_str(&message);
            }
            next = cause.source();
        }
        f.write_str(&text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A library error in the common style: its source in its message and from `source()`.
    #[derive(Debug)]
    struct Embeds(Box<dyn Error + Send + Sync>);

    impl fmt::Display for Embeds {
        fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            write!(f, "External: {}", self.0)
        }
    }

    impl Error for Embeds {
        fn source(&self) -> Option<&(dyn Error + 'static)> {
            Some(self.0.as_ref())
        }
    }

    /// A grasp-style error: its cause from `source()` only.
    #[derive(Debug, thiserror::Error)]
    #[error("reading {path}")]
    struct Ours {
        path: &'static str,
        source: std::io::Error,
    }

    fn not_found() -> std::io::Error {
        std::io::Error::new(std::io::ErrorKind::NotFound, "no such file")
    }

    #[test]
    fn chain_shows_each_cause_once() {
        let e = Ours {
            path: "/a/b",
            source: not_found(),
        };
        assert_eq!(chain(&e).to_string(), "reading /a/b: no such file");
        assert_eq!(e.to_string(), "reading /a/b");
    }

    #[test]
    fn foreign_shows_an_embedding_chain_once() {
        let e = Embeds(Box::new(Embeds(Box::new(not_found()))));
        assert_eq!(chain(&e).to_string().matches("no such file").count(), 3);
        let f = Foreign(e);
        assert_eq!(f.to_string(), "External: External: no such file");
        assert!(f.source().is_none());
    }

    #[test]
    fn foreign_keeps_the_causes_its_message_lacks() {
        let e = Embeds(Box::new(Ours {
            path: "/a/b",
            source: not_found(),
        }));
        let text = Foreign(e).to_string();
        assert_eq!(text, "External: reading /a/b: no such file");
    }
}
