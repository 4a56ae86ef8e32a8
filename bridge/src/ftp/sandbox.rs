//! The directory the FTP server serves, and the one rule for turning a client's path into a path
//! inside it.
//!
//! As PX4 (`MavlinkFTP::_constructPath`), every path is taken relative to the root: `/etc/x`, `etc/x`
//! and `./etc/x` name the same file under it. As PX4 (`_validatePath`), a path with a `..`
//! component is refused (FileProtected). Beyond PX4, which trusts its file system, a path whose
//! existing part leads out of the root through a symbolic link is refused too, and so is a final
//! component that is a dangling symbolic link (creating a file through it would land outside).

use std::ffi::OsStr;
use std::os::unix::ffi::OsStrExt;
use std::path::{Component, Path, PathBuf};

/// Why a root cannot be served.
#[derive(Debug, thiserror::Error)]
pub enum SandboxError {
    /// The root does not exist or cannot be resolved.
    #[error("FTP root {path}: {source}")]
    Root {
        /// The root as given.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The root is not a directory.
    #[error("FTP root {0} is not a directory")]
    NotADirectory(PathBuf),
}

/// Why a client's path is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// A `..` component, or a way out of the root through a symbolic link: FileProtected.
    Outside,
}

/// The served directory (canonical: no symbolic links, absolute).
#[derive(Debug, Clone)]
pub struct Sandbox {
    root: PathBuf,
}

impl Sandbox {
    /// Serves `root`, which must be an existing directory.
    pub fn new(root: &Path) -> Result<Self, SandboxError> {
        let canonical = std::fs::canonicalize(root).map_err(|source| SandboxError::Root {
            path: root.to_path_buf(),
            source,
        })?;
        if !canonical.is_dir() {
            return Err(SandboxError::NotADirectory(root.to_path_buf()));
        }
        Ok(Self { root: canonical })
    }

    /// The served directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The path inside the root that `client_path` (bytes up to the first NUL) names.
    pub fn resolve(&self, client_path: &[u8]) -> Result<PathBuf, Refused> {
        let mut rel = PathBuf::new();
        for part in client_path.split(|&b| b == b'/') {
            match part {
                b"" | b"." => {}
                b".." => return Err(Refused::Outside),
                name => rel.push(OsStr::from_bytes(name)),
            }
        }
        // `rel` has only normal components now: joining cannot leave the root lexically.
        debug_assert!(rel.components().all(|c| matches!(c, Component::Normal(_))));
        let full = self.root.join(&rel);
        // The longest prefix that exists, resolved through its links, must stay inside; what does
        // not exist yet must not be a (dangling) link.
        let mut existing = full.clone();
        let mut missing: Vec<std::ffi::OsString> = Vec::new();
        loop {
            match std::fs::canonicalize(&existing) {
                Ok(c) => {
                    if !c.starts_with(&self.root) {
                        return Err(Refused::Outside);
                    }
                    let mut out = c;
                    for m in missing.iter().rev() {
                        out.push(m);
                    }
                    return Ok(out);
                }
                Err(_) => {
                    if std::fs::symlink_metadata(&existing).is_ok() {
                        // Present but unresolvable: a dangling or looping link.
                        return Err(Refused::Outside);
                    }
                    let Some(name) = existing.file_name().map(|n| n.to_os_string()) else {
                        return Err(Refused::Outside);
                    };
                    missing.push(name);
                    if !existing.pop() || !existing.starts_with(&self.root) {
                        return Err(Refused::Outside);
                    }
                }
            }
        }
    }

    /// Whether `path` (as [`Sandbox::resolve`] gave it) is the root itself, which may be listed but
    /// not removed or renamed.
    pub fn is_root(&self, path: &Path) -> bool {
        path == self.root
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    pub(crate) fn temp_root(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "gustpilot-ftp-test-{tag}-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir
    }

    #[test]
    fn absolute_and_relative_paths_land_inside_the_root() {
        let dir = temp_root("abs");
        std::fs::create_dir(dir.join("etc")).unwrap();
        let s = Sandbox::new(&dir).unwrap();
        let want = s.root().join("etc/x");
        for p in ["/etc/x", "etc/x", "./etc/x", "//etc//./x"] {
            assert_eq!(s.resolve(p.as_bytes()), Ok(want.clone()), "{p}");
        }
        assert_eq!(s.resolve(b"/"), Ok(s.root().to_path_buf()));
        assert_eq!(s.resolve(b""), Ok(s.root().to_path_buf()));
        assert!(s.is_root(&s.resolve(b"/.").unwrap()));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn dot_dot_and_links_out_are_refused() {
        let dir = temp_root("links");
        let outside = temp_root("links-outside");
        std::fs::create_dir(dir.join("a")).unwrap();
        std::os::unix::fs::symlink(&outside, dir.join("out")).unwrap();
        std::os::unix::fs::symlink(dir.join("a"), dir.join("in")).unwrap();
        std::os::unix::fs::symlink(outside.join("nothing"), dir.join("dangling")).unwrap();
        let s = Sandbox::new(&dir).unwrap();
        for p in [
            "..",
            "../x",
            "/a/../../etc/passwd",
            "a/..",
            "out",
            "out/new",
            "/out/x/y",
            "dangling",
        ] {
            assert_eq!(s.resolve(p.as_bytes()), Err(Refused::Outside), "{p}");
        }
        // A link that stays inside is followed; "..x" is a name, not a parent.
        assert_eq!(s.resolve(b"in/f"), Ok(s.root().join("a/f")));
        assert_eq!(s.resolve(b"..x"), Ok(s.root().join("..x")));
        std::fs::remove_dir_all(dir).unwrap();
        std::fs::remove_dir_all(outside).unwrap();
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        /// Whatever the client sends, an accepted path is inside the root.
        #[test]
        fn an_accepted_path_is_always_inside_the_root(
            parts in proptest::collection::vec(
                prop_oneof![
                    Just("..".to_string()), Just(".".to_string()), Just(String::new()),
                    Just("a".to_string()), Just("out".to_string()), "[a-z.]{1,4}",
                ],
                0..8,
            ),
            lead in any::<bool>(),
        ) {
            let dir = temp_root("prop");
            let outside = temp_root("prop-outside");
            std::fs::create_dir(dir.join("a")).unwrap();
            std::os::unix::fs::symlink(&outside, dir.join("out")).unwrap();
            let s = Sandbox::new(&dir).unwrap();
            let path = format!("{}{}", if lead { "/" } else { "" }, parts.join("/"));
            if let Ok(p) = s.resolve(path.as_bytes()) {
                prop_assert!(p.starts_with(s.root()), "{path} -> {}", p.display());
                prop_assert!(!parts.iter().any(|c| c == ".."), "{path} accepted");
            }
            std::fs::remove_dir_all(dir).unwrap();
            std::fs::remove_dir_all(outside).unwrap();
        }
    }
}
