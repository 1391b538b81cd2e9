//! The mesh's log lines into the recording: every process of a mesh writes
//! `<log dir>/<process>.log` (shared::logging), and the recorder follows
//! those files as `tail -F` would, each new line a foxglove.Log message on
//! `/log` named after its process. Files are followed from where they end
//! when the recorder starts (the folder keeps earlier runs' lines), across
//! a rotation (the file's inode changes, or it is shorter than what was
//! read: read again from its start) and through a partial last line (held
//! until its newline comes).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// One line of a process's log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Line {
    pub process: String,
    /// foxglove.Log's level: 1 debug, 2 info, 3 warning, 4 error (0 unknown).
    pub level: u8,
    pub text: String,
}

/// The level of a line as shared::logging writes it
/// (`2026-12-21T23:23:20.122360Z  WARN recorder died: ...`): the first
/// word after the time stamp.
pub fn level_of(line: &str) -> u8 {
    match line.split_whitespace().nth(1) {
        Some("TRACE" | "DEBUG") => 1,
        Some("INFO") => 2,
        Some("WARN") => 3,
        Some("ERROR") => 4,
        _ => 0,
    }
}

#[derive(Debug)]
struct Followed {
    inode: u64,
    offset: u64,
    partial: Vec<u8>,
}

/// Most bytes read from one file per poll: a burst is taken over several.
const READ_MAX: usize = 1 << 20;

/// The log files of a folder, followed.
#[derive(Debug)]
pub struct Tail {
    dir: PathBuf,
    files: BTreeMap<String, Followed>,
}

impl Tail {
    /// Follow `dir`'s `*.log` files from their current ends.
    pub fn new(dir: &Path) -> Self {
        let mut t = Self {
            dir: dir.to_path_buf(),
            files: BTreeMap::new(),
        };
        for (process, path) in t.logs() {
            if let Ok(m) = std::fs::metadata(&path) {
                t.files.insert(
                    process,
                    Followed {
                        inode: m.ino(),
                        offset: m.len(),
                        partial: Vec::new(),
                    },
                );
            }
        }
        t
    }

    fn logs(&self) -> Vec<(String, PathBuf)> {
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return Vec::new();
        };
        let mut v: Vec<(String, PathBuf)> = entries
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let process = name.strip_suffix(".log")?.to_string();
                Some((process, e.path()))
            })
            .collect();
        v.sort();
        v
    }

    /// The complete lines written since the last poll. A file that appears
    /// later (a process started after the recorder) is read from its start.
    pub fn poll(&mut self) -> Vec<Line> {
        let mut out = Vec::new();
        for (process, path) in self.logs() {
            let Ok(mut f) = File::open(&path) else {
                continue;
            };
            let Ok(m) = f.metadata() else {
                continue;
            };
            let followed = self.files.entry(process.clone()).or_insert(Followed {
                inode: m.ino(),
                offset: 0,
                partial: Vec::new(),
            });
            if followed.inode != m.ino() || m.len() < followed.offset {
                // Rotated (or truncated): the new file from its start.
                *followed = Followed {
                    inode: m.ino(),
                    offset: 0,
                    partial: Vec::new(),
                };
            }
            if m.len() == followed.offset || f.seek(SeekFrom::Start(followed.offset)).is_err() {
                continue;
            }
            let mut buf = Vec::new();
            let Ok(n) = f.take(READ_MAX as u64).read_to_end(&mut buf) else {
                continue;
            };
            followed.offset += n as u64;
            followed.partial.extend_from_slice(&buf);
            let Some(end) = followed.partial.iter().rposition(|&b| b == b'\n') else {
                continue;
            };
            let rest = followed.partial.split_off(end + 1);
            let complete = std::mem::replace(&mut followed.partial, rest);
            for line in String::from_utf8_lossy(&complete).lines() {
                if line.trim().is_empty() {
                    continue;
                }
                out.push(Line {
                    process: process.clone(),
                    level: level_of(line),
                    text: line.to_string(),
                });
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn append(path: &Path, text: &str) {
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .unwrap();
        f.write_all(text.as_bytes()).unwrap();
    }

    #[test]
    fn levels_are_read_from_the_word_after_the_stamp() {
        assert_eq!(
            level_of("2026-12-21T23:23:20.122360Z  WARN recorder died"),
            3
        );
        assert_eq!(level_of("2026-12-21T23:23:20Z ERROR x"), 4);
        assert_eq!(level_of("2026-12-21T23:23:20Z  INFO x"), 2);
        assert_eq!(level_of("2026-12-21T23:23:20Z DEBUG x"), 1);
        assert_eq!(level_of("thread 'main' panicked at"), 0);
        assert_eq!(level_of(""), 0);
    }

    #[test]
    fn new_lines_only_whole_ones_across_rotation_and_late_files() {
        let dir = std::env::temp_dir().join(format!("fm_tail_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let nav = dir.join("nav200.log");
        append(&nav, "T  INFO from an earlier run\n");
        let mut tail = Tail::new(&dir);
        assert!(tail.poll().is_empty(), "earlier lines are not recorded");
        append(&nav, "T  WARN one\nT  INFO tw");
        let lines = tail.poll();
        assert_eq!(lines.len(), 1);
        assert_eq!((lines[0].process.as_str(), lines[0].level), ("nav200", 3));
        assert_eq!(lines[0].text, "T  WARN one");
        append(&nav, "o\n");
        assert_eq!(tail.poll()[0].text, "T  INFO two");
        // A process started after the recorder: its file from the start.
        append(&dir.join("lrf.log"), "T ERROR lrf up\n");
        // Rotation: renamed away, a new file with the same name.
        std::fs::rename(&nav, dir.join("nav200.log.1")).unwrap();
        append(&nav, "T  INFO after rotation\n");
        let lines = tail.poll();
        let texts: Vec<(&str, &str)> = lines
            .iter()
            .map(|l| (l.process.as_str(), l.text.as_str()))
            .collect();
        assert_eq!(
            texts,
            [
                ("lrf", "T ERROR lrf up"),
                ("nav200", "T  INFO after rotation")
            ]
        );
        assert!(tail.poll().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
