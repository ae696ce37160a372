//! Interrupt-driven USARTs: USART1 carries the link (RX and TX rings), USART2 the event log
//! (TX only). The interrupt handlers only move bytes; the main loop owns the board.
//!
//! The rings and the peripherals live in `critical_section::Mutex`es, shared by the handler
//! and the main loop without `unsafe`.

use core::cell::RefCell;
use core::ops::Deref;

use critical_section::Mutex;
use stm32f4::stm32f405 as pac;

use crate::ring::Ring;

/// The link's speed (DESIGN.md: at >= 921600 baud a frame costs well under a ms of the budget).
pub const LINK_BAUD: u32 = 921_600;
/// The event log's speed: up to 100 lines of ~70 bytes a second fit at 115200.
pub const LOG_BAUD: u32 = 115_200;

/// One USART with its rings.
#[derive(Debug)]
pub struct Port<U, const RX: usize, const TX: usize> {
    usart: U,
    rx: Ring<RX>,
    tx: Ring<TX>,
    /// Bytes were lost since the main loop last asked (RX ring full or a hardware overrun).
    rx_lost: bool,
    /// Bytes the main loop could not queue for sending since boot (TX ring full).
    tx_dropped: u32,
}

type Shared<T> = Mutex<RefCell<Option<T>>>;

/// The link: a Reading is 55 bytes on the wire, a Drive 19: 256 bytes hold 13 Drives of RX
/// and 512 bytes about 9 frames of TX.
pub static LINK: Shared<Port<pac::USART1, 256, 512>> = Mutex::new(RefCell::new(None));
/// The event log: a burst of ~25 lines before anything is dropped.
pub static LOG: Shared<Port<pac::USART2, 1, 2048>> = Mutex::new(RefCell::new(None));

impl<U: Deref<Target = pac::usart1::RegisterBlock>, const RX: usize, const TX: usize>
    Port<U, RX, TX>
{
    fn new(usart: U, pclk_hz: u32, baud: u32, receive: bool) -> Self {
        // Oversampling by 16: BRR = pclk / baud, 4 bits of fraction (RM0090 30.3.4).
        let brr = (pclk_hz + baud / 2) / baud;
        usart.brr().write(|w| {
            w.div_mantissa()
                .set((brr >> 4) as u16)
                .div_fraction()
                .set((brr & 0xf) as u8)
        });
        usart.cr1().write(|w| {
            w.ue().set_bit().te().set_bit();
            if receive {
                w.re().set_bit().rxneie().set_bit();
            }
            w
        });
        Self {
            usart,
            rx: Ring::new(),
            tx: Ring::new(),
            rx_lost: false,
            tx_dropped: 0,
        }
    }

    /// The interrupt handler's work: one received byte in, the next byte to send out.
    fn service(&mut self) {
        let sr = self.usart.sr().read();
        if sr.rxne().bit_is_set() || sr.ore().bit_is_set() {
            // Reading DR after SR also clears an overrun.
            let b = self.usart.dr().read().dr().bits() as u8;
            if !self.rx.push(b) || sr.ore().bit_is_set() {
                self.rx_lost = true;
            }
        }
        if sr.txe().bit_is_set() && self.usart.cr1().read().txeie().bit_is_set() {
            match self.tx.pop() {
                Some(b) => {
                    self.usart.dr().write(|w| w.dr().set(u16::from(b)));
                }
                None => {
                    self.usart.cr1().modify(|_, w| w.txeie().clear_bit());
                }
            }
        }
    }

    /// Queues `bytes` whole, or none of them if they do not fit (a partial frame would only
    /// cost the receiver a CRC error), and starts sending.
    fn send(&mut self, bytes: &[u8]) -> bool {
        if self.tx.free() < bytes.len() {
            self.tx_dropped = self.tx_dropped.wrapping_add(1);
            return false;
        }
        for &b in bytes {
            self.tx.push(b);
        }
        self.pump();
        if self.tx.free() < TX {
            self.usart.cr1().modify(|_, w| w.txeie().set_bit());
        }
        true
    }

    /// Writes queued bytes while the data register is empty. On silicon that is a byte or two,
    /// and the TXE interrupt sends the rest. QEMU 7.2 transmits synchronously (TXE never clears)
    /// and raises no TXE interrupt at all, so there this sends everything.
    fn pump(&mut self) {
        while self.usart.sr().read().txe().bit_is_set() {
            match self.tx.pop() {
                Some(b) => {
                    self.usart.dr().write(|w| w.dr().set(u16::from(b)));
                }
                None => break,
            }
        }
    }
}

/// Configures the pins (USART1 TX PA9, RX PA10; USART2 TX PA2; all AF7) and both ports.
pub fn init(
    rcc: &pac::RCC,
    gpioa: &pac::GPIOA,
    usart1: pac::USART1,
    usart2: pac::USART2,
    pclk1_hz: u32,
    pclk2_hz: u32,
) {
    rcc.ahb1enr().modify(|_, w| w.gpioaen().set_bit());
    rcc.apb2enr().modify(|_, w| w.usart1en().set_bit());
    rcc.apb1enr().modify(|_, w| w.usart2en().set_bit());
    gpioa.afrh().modify(|_, w| w.afrh9().af7().afrh10().af7());
    gpioa.afrl().modify(|_, w| w.afrl2().af7());
    gpioa.moder().modify(|_, w| {
        w.moder9()
            .alternate()
            .moder10()
            .alternate()
            .moder2()
            .alternate()
    });
    let link = Port::new(usart1, pclk2_hz, LINK_BAUD, true);
    let log = Port::new(usart2, pclk1_hz, LOG_BAUD, false);
    critical_section::with(|cs| {
        LINK.borrow_ref_mut(cs).replace(link);
        LOG.borrow_ref_mut(cs).replace(log);
    });
}

/// The USART1 interrupt's body.
pub fn service_link() {
    critical_section::with(|cs| {
        if let Some(p) = LINK.borrow_ref_mut(cs).as_mut() {
            p.service();
        }
    });
}

/// The USART2 interrupt's body.
pub fn service_log() {
    critical_section::with(|cs| {
        if let Some(p) = LOG.borrow_ref_mut(cs).as_mut() {
            p.service();
        }
    });
}

/// Takes up to `buf.len()` received link bytes; returns how many, and whether bytes were lost
/// since the last call.
pub fn take_link_rx(buf: &mut [u8]) -> (usize, bool) {
    critical_section::with(|cs| {
        let mut port = LINK.borrow_ref_mut(cs);
        let Some(p) = port.as_mut() else {
            return (0, false);
        };
        let mut n = 0;
        while n < buf.len() {
            match p.rx.pop() {
                Some(b) => {
                    buf[n] = b;
                    n += 1;
                }
                None => break,
            }
        }
        (n, core::mem::take(&mut p.rx_lost))
    })
}

/// Queues a complete frame on the link.
pub fn send_link(bytes: &[u8]) -> bool {
    critical_section::with(|cs| {
        LINK.borrow_ref_mut(cs)
            .as_mut()
            .is_some_and(|p| p.send(bytes))
    })
}

/// Queues an event log line.
pub fn send_log(bytes: &[u8]) -> bool {
    critical_section::with(|cs| {
        LOG.borrow_ref_mut(cs)
            .as_mut()
            .is_some_and(|p| p.send(bytes))
    })
}
