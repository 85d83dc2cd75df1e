use super::*;
use crate::shutdown::shutdown_pair;
use crate::supervisor::{Stage, StageContext, StageError};
use halo_hal::clock::MonotonicClock;
use std::sync::atomic::{AtomicBool, Ordering};
use tokio::net::UnixDatagram;

fn airframe() -> Airframe {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/airframes/sim-5cam.toml"
    );
    let mut a = halo_config::load(std::path::Path::new(p)).unwrap();
    a.supervisor.stage_stall_ms = 150;
    a.supervisor.status_interval_ms = 100;
    a
}

struct Worker {
    hang: Arc<AtomicBool>,
}
impl Stage for Worker {
    fn run(&mut self, ctx: &StageContext) -> Result<(), StageError> {
        ctx.set_ready();
        while !ctx.should_stop() {
            if !self.hang.load(Ordering::SeqCst) {
                ctx.beat();
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(())
    }
}

struct OneWorker(Arc<AtomicBool>);
impl Pipeline for OneWorker {
    fn start<'a>(
        &'a mut self,
        _: &'a Airframe,
        _: &'a Bus,
    ) -> BoxFuture<'a, Result<Vec<StageSpec>, RunError>> {
        let hang = Arc::clone(&self.0);
        Box::pin(async move {
            Ok(vec![StageSpec {
                name: "worker",
                factory: Box::new(move || {
                    Ok(Box::new(Worker {
                        hang: Arc::clone(&hang),
                    }) as Box<dyn Stage>)
                }),
            }])
        })
    }
}

struct Listener {
    sock: UnixDatagram,
    _dir: tempfile::TempDir,
    path: String,
}

impl Listener {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let sock = UnixDatagram::bind(&path).unwrap();
        Self {
            sock,
            path: path.to_str().unwrap().to_owned(),
            _dir: dir,
        }
    }
    async fn next(&self) -> String {
        let mut buf = [0u8; 1024];
        let n = self.sock.recv(&mut buf).await.unwrap();
        String::from_utf8_lossy(&buf[..n]).into_owned()
    }
    /// Messages received until `pred` matches one (which is returned last).
    async fn until(&self, pred: impl Fn(&str) -> bool) -> Vec<String> {
        let mut seen = Vec::new();
        loop {
            let m = self.next().await;
            let hit = pred(&m);
            seen.push(m);
            if hit {
                return seen;
            }
        }
    }
}

fn platform(l: &Listener, hang: Arc<AtomicBool>, reload: Option<Reload>) -> Platform {
    Platform {
        clock: Arc::new(MonotonicClock),
        notifier: Notifier::to_socket(&l.path).unwrap(),
        watchdog: Some(Duration::from_millis(100)),
        pipeline: Box::new(OneWorker(hang)),
        reload,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ready_watchdog_and_a_hung_stage() {
    let l = Listener::new();
    let hang = Arc::new(AtomicBool::new(false));
    let (trigger, shutdown) = shutdown_pair();
    let task = tokio::spawn(run(
        airframe(),
        platform(&l, Arc::clone(&hang), None),
        shutdown,
    ));
    l.until(|m| m == "READY=1").await;
    l.until(|m| m == "WATCHDOG=1").await;
    l.until(|m| m.starts_with("STATUS=ACTIVE")).await;
    // The stage hangs: the watchdog pings stop and the status turns CRITICAL.
    hang.store(true, Ordering::SeqCst);
    l.until(|m| m.starts_with("STATUS=CRITICAL") && m.contains("worker"))
        .await;
    let mut after = Vec::new();
    for _ in 0..4 {
        after.push(l.next().await);
    }
    assert!(after.iter().all(|m| m != "WATCHDOG=1"), "{after:?}");
    // It resumes: pings resume.
    hang.store(false, Ordering::SeqCst);
    l.until(|m| m == "WATCHDOG=1").await;
    trigger.trigger();
    tokio::time::timeout(Duration::from_secs(1), task)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    l.until(|m| m == "STOPPING=1").await;
}

#[tokio::test(start_paused = true)]
async fn reload_applies_a_valid_config_and_rejects_an_invalid_one() {
    let l = Listener::new();
    let (tx, rx) = mpsc::unbounded_channel();
    let valid = Arc::new(AtomicBool::new(false));
    let v = Arc::clone(&valid);
    let reload = Reload {
        requests: rx,
        load: Box::new(move || {
            if v.load(Ordering::SeqCst) {
                Ok(airframe())
            } else {
                Err(ConfigErrors(vec![halo_config::FieldError {
                    file: "x.toml".into(),
                    field: "vehicle.radius-m".into(),
                    value: "-1".into(),
                    rule: "must be >= 0.05".into(),
                }]))
            }
        }),
    };
    let (trigger, shutdown) = shutdown_pair();
    let mut p = platform(&l, Arc::new(AtomicBool::new(false)), Some(reload));
    p.watchdog = None;
    let task = tokio::spawn(run(airframe(), p, shutdown));
    l.until(|m| m == "READY=1").await;
    tx.send(()).unwrap();
    l.until(|m| m.contains("reload rejected")).await;
    valid.store(true, Ordering::SeqCst);
    tx.send(()).unwrap();
    l.until(|m| m == "RELOADING=1").await;
    // The rebuilt pipeline becomes ready again.
    l.until(|m| m == "READY=1").await;
    trigger.trigger();
    task.await.unwrap().unwrap();
}
