//! PostgreSQL as a test peer (Debian's `postgresql`): a server of its own
//! for one test, `initdb` and `pg_ctl` in a temporary directory on a free
//! port, stopped and removed on drop. A test asks
//! `support::peers::peer("postgresql")` before starting one.

use std::os::unix::fs::MetadataExt;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use crate::support::app::{free_port, temp_dir};
use crate::support::peers::locate;

/// A PostgreSQL server of its own, stopped (and removed) on drop.
pub struct Postgres {
    bin: PathBuf,
    data: PathBuf,
    pub url: String,
}

/// (uid, gid) of the `postgres` user: initdb refuses to run as root.
fn postgres_user() -> Option<(u32, u32)> {
    let passwd = std::fs::read_to_string("/etc/passwd").ok()?;
    let line = passwd.lines().find(|l| l.starts_with("postgres:"))?;
    let f: Vec<&str> = line.split(':').collect();
    Some((f.get(2)?.parse().ok()?, f.get(3)?.parse().ok()?))
}

impl Postgres {
    pub fn start(name: &str) -> Postgres {
        let bin = locate("postgresql")
            .expect("PostgreSQL: the test asks support::peers::peer(\"postgresql\") first");
        let data = temp_dir(name).join("pg");
        std::fs::create_dir_all(&data).unwrap();
        let root = std::fs::metadata("/proc/self").map(|m| m.uid() == 0);
        let user = match root {
            Ok(true) => {
                let (uid, gid) = postgres_user().expect("a postgres user to run PostgreSQL as");
                std::os::unix::fs::chown(&data, Some(uid), Some(gid)).unwrap();
                Some((uid, gid))
            }
            _ => None,
        };
        let run = |program: &str, args: &[&str]| {
            let mut cmd = Command::new(bin.join(program));
            cmd.args(args).stdout(Stdio::null()).stderr(Stdio::piped());
            if let Some((uid, gid)) = user {
                cmd.uid(uid).gid(gid);
            }
            let out = cmd.output().unwrap_or_else(|e| panic!("{program}: {e}"));
            assert!(
                out.status.success(),
                "{program} {args:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        };
        let d = data.to_str().unwrap();
        run(
            "initdb",
            &[
                "-D",
                d,
                "-A",
                "trust",
                "-U",
                "ctaflow",
                "-E",
                "UTF8",
                "--locale=C",
            ],
        );
        let port = free_port();
        // Durability is PostgreSQL's own, tested by its authors: off here
        // for speed. The socket goes in the data directory.
        let options = format!(
            "-p {port} -c listen_addresses=127.0.0.1 -c unix_socket_directories={d} \
             -c fsync=off -c synchronous_commit=off -c full_page_writes=off"
        );
        let log = data.join("server.log");
        run(
            "pg_ctl",
            &[
                "-D",
                d,
                "-l",
                log.to_str().unwrap(),
                "-w",
                "-t",
                "60",
                "-o",
                &options,
                "start",
            ],
        );
        Postgres {
            bin,
            data,
            url: format!("postgres://ctaflow@127.0.0.1:{port}/postgres"),
        }
    }

    /// A connection for checks made behind the servers' backs.
    pub async fn pool(&self) -> sqlx::PgPool {
        sqlx::PgPool::connect(&self.url)
            .await
            .expect("connect to the test PostgreSQL")
    }

    /// A fresh database on this server, for one test's store.
    pub async fn database(&self, name: &str) -> String {
        let db = self.pool().await;
        sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
            .execute(&db)
            .await
            .unwrap();
        db.close().await;
        self.url.replace("/postgres", &format!("/{name}"))
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        let mut cmd = Command::new(self.bin.join("pg_ctl"));
        cmd.args([
            "-D",
            self.data.to_str().unwrap_or_default(),
            "-m",
            "immediate",
            "stop",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
        if let Ok(m) = std::fs::metadata(&self.data) {
            cmd.uid(m.uid()).gid(m.gid());
        }
        let _ = cmd.status();
        let _ = std::fs::remove_dir_all(&self.data);
    }
}
