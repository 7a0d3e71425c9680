//! Where this user's iceoryx2 resources live, private to the user (issue 14): a directory only
//! the user can open, and a file-name prefix of the user's own, so that another local user can
//! neither read, write nor squat the files of a run, nor stop every later run by corrupting a
//! shared file.
//!
//! - The root: `$HIL_IPC_DIR` if set; else, for root, `/run/gimbal-hil` (only root can create
//!   it there); else `$XDG_RUNTIME_DIR/gimbal-hil` when that directory exists (the user's own,
//!   0700, made by the login manager); else `$TMPDIR/gimbal-hil-<uid>` (`/tmp`: there another
//!   user can create it first, and it is then refused). It is created with mode 0700; one that exists must be
//!   a directory (not a symbolic link), owned by this user, and closed to group and others
//!   (mode `& 0o077 == 0`), or it is refused with what was found ([`IpcDirError`]).
//! - The prefix `iox2_hil<uid>_` names every file iceoryx2 creates outside the root (its shared
//!   memory in `/dev/shm`), so two users' files never share a name.
//! - iceoryx2 creates its global management segment (`…global_mgmt` in `/dev/shm`) readable
//!   and writable by everyone (0666); [`seal_global_segment`] refuses one another user owns
//!   and makes ours 0600.

use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The environment variable that chooses the root directory.
pub const IPC_DIR_ENV: &str = "HIL_IPC_DIR";

/// Why this user's iceoryx2 directory cannot be used.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum IpcDirError {
    #[error("iceoryx2 directory {path}: cannot create it: {detail}")]
    Create { path: PathBuf, detail: String },
    #[error(
        "iceoryx2 directory {path}: {found}, not a directory of this user's: refused (another \
         user may have created it first); remove it, or choose another with {IPC_DIR_ENV}"
    )]
    NotADirectory { path: PathBuf, found: String },
    #[error(
        "iceoryx2 directory {path}: owned by uid {owner}, not by this user (uid {me}): refused \
         (another user may have created it first); remove it, or choose another with \
         {IPC_DIR_ENV}"
    )]
    NotOurs { path: PathBuf, owner: u32, me: u32 },
    #[error(
        "iceoryx2 directory {path}: mode {mode:04o} lets other users in: refused; `chmod 700` \
         it, or remove it"
    )]
    Open { path: PathBuf, mode: u32 },
    #[error(
        "iceoryx2 management segment {path}: owned by uid {owner}, not by this user (uid {me}): \
         refused (another user created it to interfere); remove it"
    )]
    SegmentNotOurs { path: PathBuf, owner: u32, me: u32 },
    #[error("iceoryx2 management segment {path}: cannot make it private: {detail}")]
    Seal { path: PathBuf, detail: String },
}

/// This process's effective user id.
pub fn euid() -> u32 {
    nix::unistd::geteuid().as_raw()
}

/// The root directory this user's runs use (not checked: see [`private_root`]).
pub fn root_dir() -> PathBuf {
    if let Some(d) = std::env::var_os(IPC_DIR_ENV).filter(|d| !d.is_empty()) {
        return PathBuf::from(d);
    }
    let run = Path::new("/run");
    if euid() == 0 && run.is_dir() {
        return run.join("gimbal-hil");
    }
    if let Some(x) = std::env::var_os("XDG_RUNTIME_DIR").filter(|d| !d.is_empty()) {
        let x = PathBuf::from(x);
        if x.is_dir() {
            return x.join("gimbal-hil");
        }
    }
    std::env::temp_dir().join(format!("gimbal-hil-{}", euid()))
}

/// The prefix of every iceoryx2 file of this user's runs.
pub fn prefix() -> String {
    format!("iox2_hil{}_", euid())
}

/// Creates `dir` (mode 0700) or checks the one there: a directory, this user's, closed to
/// others. Its parents are created when missing (with the default mode).
pub fn private_root(dir: &Path) -> Result<(), IpcDirError> {
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        if !parent.exists() {
            std::fs::create_dir_all(parent).map_err(|e| IpcDirError::Create {
                path: dir.to_path_buf(),
                detail: e.to_string(),
            })?;
        }
    }
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => {
            return Err(IpcDirError::Create {
                path: dir.to_path_buf(),
                detail: e.to_string(),
            })
        }
    }
    check_private(dir)
}

/// `dir` is a directory (not a symbolic link) of this user's, closed to group and others.
fn check_private(dir: &Path) -> Result<(), IpcDirError> {
    let path = dir.to_path_buf();
    let m = std::fs::symlink_metadata(dir).map_err(|e| IpcDirError::Create {
        path: path.clone(),
        detail: e.to_string(),
    })?;
    let ft = m.file_type();
    if !ft.is_dir() {
        let found = if ft.is_symlink() {
            "a symbolic link"
        } else {
            "not a directory"
        };
        return Err(IpcDirError::NotADirectory {
            path,
            found: found.into(),
        });
    }
    let me = euid();
    if m.uid() != me {
        return Err(IpcDirError::NotOurs {
            path,
            owner: m.uid(),
            me,
        });
    }
    let mode = m.permissions().mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(IpcDirError::Open { path, mode });
    }
    Ok(())
}

/// Refuses a global management segment of `prefix` in `shm_dir` that another user owns, and
/// makes this user's 0600 (iceoryx2 creates it 0666). Where `shm_dir` does not exist (not
/// Linux) there is nothing to do.
pub fn seal_global_segment(shm_dir: &Path, prefix: &str) -> Result<(), IpcDirError> {
    let Ok(entries) = std::fs::read_dir(shm_dir) else {
        return Ok(());
    };
    let me = euid();
    for e in entries.flatten() {
        let name = e.file_name();
        let name = name.to_string_lossy();
        if !(name.starts_with(prefix) && name.ends_with("global_mgmt")) {
            continue;
        }
        let path = e.path();
        let Ok(m) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        if m.uid() != me {
            return Err(IpcDirError::SegmentNotOurs {
                path,
                owner: m.uid(),
                me,
            });
        }
        if m.permissions().mode() & 0o077 != 0 {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).map_err(
                |e| IpcDirError::Seal {
                    path: path.clone(),
                    detail: e.to_string(),
                },
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_root_is_created_0700_and_an_open_or_foreign_one_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("a/b/gimbal-hil");
        private_root(&dir).unwrap();
        let mode = std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        // Again: the same directory is accepted.
        private_root(&dir).unwrap();
        // Opened to others: refused, naming the mode.
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = private_root(&dir).unwrap_err();
        assert!(matches!(e, IpcDirError::Open { mode: 0o777, .. }), "{e}");
        assert!(e.to_string().contains("chmod 700"), "{e}");
        // A symbolic link (to a private directory even): refused.
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        let link = tmp.path().join("link");
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        let e = private_root(&link).unwrap_err();
        assert!(matches!(e, IpcDirError::NotADirectory { .. }), "{e}");
        // A file where the directory should be: refused.
        let file = tmp.path().join("file");
        std::fs::write(&file, b"").unwrap();
        assert!(matches!(
            private_root(&file).unwrap_err(),
            IpcDirError::NotADirectory { .. }
        ));
    }

    #[test]
    fn an_open_management_segment_of_ours_is_made_0600_and_others_left_alone() {
        let tmp = tempfile::tempdir().unwrap();
        let ours = tmp.path().join("iox2_hil7_abc_node.0_10_0.global_mgmt");
        let other = tmp.path().join("iox2_abc_node.0_10_0.global_mgmt");
        for p in [&ours, &other] {
            std::fs::write(p, b"x").unwrap();
            std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o666)).unwrap();
        }
        seal_global_segment(tmp.path(), "iox2_hil7_").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&ours), 0o600);
        assert_eq!(mode(&other), 0o666, "not of the prefix: untouched");
        seal_global_segment(&tmp.path().join("absent"), "x").unwrap();
    }
}
