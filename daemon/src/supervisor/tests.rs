use super::*;
use halo_hal::clock::MockClock;
use std::sync::atomic::{AtomicBool, AtomicU32};

fn cfg() -> SupervisorConfig {
    SupervisorConfig {
        backoff_min: Duration::from_millis(100),
        backoff_max: Duration::from_millis(350),
        stall_after: Duration::from_millis(500),
    }
}

struct Behave<F: FnMut(&StageContext) -> Result<(), StageError> + Send>(F);
impl<F: FnMut(&StageContext) -> Result<(), StageError> + Send> Stage for Behave<F> {
    fn run(&mut self, ctx: &StageContext) -> Result<(), StageError> {
        (self.0)(ctx)
    }
}

fn spec<F>(name: &'static str, f: F) -> StageSpec
where
    F: FnMut(&StageContext) -> Result<(), StageError> + Send + Clone + 'static,
{
    StageSpec {
        name,
        factory: Box::new(move || Ok(Box::new(Behave(f.clone())) as Box<dyn Stage>)),
    }
}

/// Poll until an event matching `want` appears (real threads need real time).
fn poll_until(sup: &mut Supervisor, want: impl Fn(&Event) -> bool) -> Vec<Event> {
    let mut seen = Vec::new();
    for _ in 0..2000 {
        let ev = sup.poll();
        let hit = ev.iter().any(&want);
        seen.extend(ev);
        if hit {
            return seen;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    panic!("event never came; saw {seen:?}");
}

#[test]
fn failing_stage_is_restarted_with_capped_exponential_backoff() {
    let clock = MockClock::new(1_000);
    let runs = Arc::new(AtomicU32::new(0));
    let r = Arc::clone(&runs);
    let mut sup = Supervisor::new(
        vec![spec("flaky", move |_| {
            r.fetch_add(1, Ordering::SeqCst);
            Err(StageError::new(StageErrorKind::Device, "camera gone"))
        })],
        Arc::new(clock.clone()),
        cfg(),
    );
    let mut delays = Vec::new();
    for _ in 0..4 {
        let ev = poll_until(&mut sup, |e| matches!(e, Event::Failed { .. }));
        let Some(Event::Failed {
            restart_in, error, ..
        }) = ev.into_iter().find(|e| matches!(e, Event::Failed { .. }))
        else {
            unreachable!()
        };
        assert_eq!(error.kind, StageErrorKind::Device);
        delays.push(restart_in);
        assert!(!sup.liveness().all_alive);
        assert_eq!(sup.liveness().unhealthy, vec!["flaky"]);
        // Not restarted before the backoff has passed...
        clock.advance_ns(dur_ns(restart_in) - 1);
        assert!(sup.poll().is_empty());
        // ...and restarted once it has.
        clock.advance_ns(1);
        let ev = sup.poll();
        assert!(
            matches!(ev[0], Event::Started { stage: "flaky", .. }),
            "{ev:?}"
        );
    }
    let ms = |m| Duration::from_millis(m);
    assert_eq!(delays, vec![ms(100), ms(200), ms(350), ms(350)]);
    poll_until(&mut sup, |e| matches!(e, Event::Failed { .. }));
    assert_eq!(runs.load(Ordering::SeqCst), 5);
}

#[test]
fn a_panic_is_reported_not_ignored() {
    let clock = MockClock::new(0);
    #[allow(clippy::panic)]
    let mut sup = Supervisor::new(
        vec![spec("boom", |_| panic!("index out of range"))],
        Arc::new(clock),
        cfg(),
    );
    let ev = poll_until(&mut sup, |e| matches!(e, Event::Failed { .. }));
    let failed = ev.iter().find_map(|e| match e {
        Event::Failed { error, .. } => Some(error.clone()),
        _ => None,
    });
    let failed = failed.unwrap();
    assert_eq!(failed.kind, StageErrorKind::Panicked);
    assert!(failed.message.contains("index out of range"));
}

#[test]
fn silent_stage_is_stalled_until_it_beats_again() {
    let clock = MockClock::new(0);
    let go_silent = Arc::new(AtomicBool::new(false));
    let g = Arc::clone(&go_silent);
    let mut sup = Supervisor::new(
        vec![spec("worker", move |ctx: &StageContext| {
            ctx.set_ready();
            while !ctx.should_stop() {
                if !g.load(Ordering::SeqCst) {
                    ctx.beat();
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Ok(())
        })],
        Arc::new(clock.clone()),
        cfg(),
    );
    poll_until(&mut sup, |e| matches!(e, Event::Started { .. }));
    for _ in 0..1000 {
        if sup.liveness().all_ready {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(sup.liveness().all_alive && sup.liveness().all_ready);
    go_silent.store(true, Ordering::SeqCst);
    std::thread::sleep(Duration::from_millis(20));
    clock.advance_ns(dur_ns(Duration::from_millis(501)));
    let ev = sup.poll();
    assert!(
        matches!(
            ev[..],
            [Event::Stalled {
                stage: "worker",
                ..
            }]
        ),
        "{ev:?}"
    );
    assert!(!sup.liveness().all_alive);
    go_silent.store(false, Ordering::SeqCst);
    poll_until(&mut sup, |e| {
        matches!(e, Event::Recovered { stage: "worker" })
    });
    assert!(sup.liveness().all_alive);
    assert!(sup.stop(Duration::from_secs(1)).is_empty());
}

#[test]
fn finished_stage_is_not_restarted() {
    let clock = MockClock::new(0);
    let mut sup = Supervisor::new(
        vec![spec("once", |_| Ok(()))],
        Arc::new(clock.clone()),
        cfg(),
    );
    poll_until(&mut sup, |e| matches!(e, Event::Finished { stage: "once" }));
    clock.advance_ns(dur_ns(Duration::from_secs(60)));
    assert!(sup.poll().is_empty());
    assert!(sup.liveness().all_alive);
}

#[test]
fn stop_reports_stages_that_ignore_it() {
    let clock = MockClock::new(0);
    let release = Arc::new(AtomicBool::new(false));
    let r = Arc::clone(&release);
    let mut sup = Supervisor::new(
        vec![
            spec("polite", |ctx: &StageContext| {
                while !ctx.should_stop() {
                    std::thread::sleep(Duration::from_millis(1));
                }
                Ok(())
            }),
            spec("stuck", move |_| {
                while !r.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                Ok(())
            }),
        ],
        Arc::new(clock),
        cfg(),
    );
    sup.poll();
    assert_eq!(sup.stop(Duration::from_millis(100)), vec!["stuck"]);
    release.store(true, Ordering::SeqCst);
}

#[test]
fn factory_errors_count_as_failures() {
    let clock = MockClock::new(0);
    let mut sup = Supervisor::new(
        vec![StageSpec {
            name: "model",
            factory: Box::new(|| Err(StageError::new(StageErrorKind::Setup, "no model"))),
        }],
        Arc::new(clock),
        cfg(),
    );
    let ev = sup.poll();
    assert!(
        matches!(&ev[..], [Event::Failed { stage: "model", .. }]),
        "{ev:?}"
    );
}
